#!/bin/sh
# Same-accuracy check of the numerics-altering speed options: the `small` preset on the
# demo data for a few epochs, 3 seeds, each option on and off; prints val brier-minFDE6 per run.
#   sh benchmarks/accuracy/run.sh DATA OUTDIR [variants...]
set -e
DATA=$1; OUT=$2; shift 2
HERE=$(dirname "$0")
for v in "$@"; do
  for seed in 1 2 3; do
    grep -qs "done" "$OUT/$v-s$seed/train.log" && continue
    rm -rf "$OUT/$v-s$seed"
    pctp-sumo train --data "$DATA" --config "$HERE/$v.toml" \
      --out "$OUT/$v-s$seed" --seed "$seed" --quiet
  done
done
python "$HERE/table.py" "$OUT" "$@"
