#!/usr/bin/env bash
# The GPU smoke check: everything the CUDA path does, once, in under 5 minutes, on data it makes
# itself (no SUMO, no data/demo, no network). Run from the repository root:
#   bash benchmarks/gpu_smoke.sh                 # on the first CUDA card; writes gpu_smoke/summary.json
#   bash benchmarks/gpu_smoke.sh --device cpu    # the stages that run without a GPU (tests/test_gpu_smoke.py)
#   OUT=elsewhere bash benchmarks/gpu_smoke.sh   # another output folder
#   SMOKE_LIMIT_SCALE=4 bash ...                 # every time limit 4x (a slow or shared machine)
# Stages (each under its own `timeout`, and none starts past the 290 s deadline; --device cpu skips
# those that need CUDA, and compile):
#   preflight     every torch API the code calls, tried on the device (benchmarks/gpu_smoke.py)
#   fixtures      a tiny AV2-layout dataset (tests/av2_fixtures.py: Parquet + map JSON)
#   cuda_tests    tests/test_cuda.py (GPU against CPU, autocast, train/predict on the card)
#   train_bf16    `pctp-sumo train` tiny, bf16, grad clipping, grad-norm loss balance, 2 loader workers
#   train_fp16    the same in fp16 (gradient scaler)
#   resume        --resume of the finished bf16 run (checkpoint and RNG states back onto the device)
#   eval          `pctp-sumo eval --device`, timed
#   ddp           2 ranks under torchrun on one card (gloo: NCCL refuses two ranks on one GPU)
#   probe         paper-size steps in fp32, TF32 and bf16: ms/step, peak memory, host syncs/step
#   compile       a short run with [train] compile = true
# Output: OUT/summary.json (every stage's status and seconds, the preflight and the probe), one log
# per stage in OUT/. Exit status 0 when every stage that ran passed.
set -uo pipefail
DEVICE=cuda
while [ $# -gt 0 ]; do
    case "$1" in
        --device) DEVICE=$2; shift 2 ;;
        *) echo "gpu_smoke.sh: unknown argument $1 (expected --device cpu|cuda)" >&2; exit 2 ;;
    esac
done
OUT=${OUT:-gpu_smoke}
# OUT is this script's own: a non-empty folder it did not make is refused, its own is emptied
if [ -d "$OUT" ] && [ -n "$(ls -A "$OUT")" ] && [ ! -f "$OUT/.gpu_smoke" ]; then
    echo "gpu_smoke.sh: $OUT: a non-empty folder not written by gpu_smoke.sh; set OUT to another" >&2; exit 2
fi
rm -rf "$OUT"
mkdir -p "$OUT/stages" "$OUT/runs" && touch "$OUT/.gpu_smoke"
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1 OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
export PCTP_SUMO_CACHE=${PCTP_SUMO_CACHE:-$PWD/$OUT/cache}
PY=${PYTHON:-python3}
# SMOKE_LIMIT_SCALE multiplies every stage limit and the deadline (a slow or shared CPU machine)
SCALE=${SMOKE_LIMIT_SCALE:-1}
DEADLINE=$(( $(date +%s) + 290 * SCALE ))
FAILED=0
N=0  # stage number: the summary lists the stages in the order they ran

# stage NAME LIMIT_S CMD...: run CMD under `timeout`, log to OUT/NAME.log, record OUT/stages/NAME.json
stage() {
    local name=$1 limit=$(( $2 * SCALE )); shift 2
    N=$(( N + 1 )); local record=$OUT/stages/$(printf %02d $N)_$name.json
    local left=$(( DEADLINE - $(date +%s) ))
    if [ "$left" -lt 5 ]; then
        printf '{"stage": "%s", "status": "skipped", "why": "deadline", "seconds": 0, "limit_s": 0}\n' "$name" > "$record"
        echo "[$name] skipped: past the deadline"; return
    fi
    [ "$limit" -gt "$left" ] && limit=$left
    local t0=$(date +%s%N)
    timeout --kill-after=5 "$limit" "$@" > "$OUT/$name.log" 2>&1
    local rc=$?
    local ms=$(( ($(date +%s%N) - t0) / 1000000 ))
    local s=$(( ms / 1000 )).$(( ms % 1000 / 100 ))
    local status=ok
    if [ $rc -eq 124 ] || [ $rc -eq 137 ]; then status=timeout; elif [ $rc -ne 0 ]; then status=failed; fi
    [ $status = ok ] || FAILED=1
    printf '{"stage": "%s", "status": "%s", "rc": %d, "seconds": %s, "limit_s": %d}\n' "$name" "$status" $rc "$s" "$limit" > "$record"
    echo "[$name] $status in $s s (limit $limit s)"
    [ $status = ok ] || tail -5 "$OUT/$name.log" | sed "s/^/[$name]   /"
}
skip() {
    N=$(( N + 1 ))
    printf '{"stage": "%s", "status": "skipped", "why": "%s", "seconds": 0, "limit_s": 0}\n' "$1" "$2" > "$OUT/stages/$(printf %02d $N)_$1.json"
    echo "[$1] skipped: $2"
}
train_cfg() {  # train_cfg FILE PRECISION [EXTRA]: the tiny preset with every feature the check covers
    printf 'preset = "tiny"\n[train]\nepochs = 2\nsteps_per_epoch = 3\nprecision = "%s"\ngrad_clip = 1.0\nloss_balance = "grad_norm"\nbalance_every = 1\nnum_workers = 2\n' "$2" > "$1"
    if [ $# -gt 2 ]; then printf '%s\n' "$3" >> "$1"; fi
}
CLI="$PY -m pctp_sumo.cli"
DATA=$OUT/data
RUNS=$OUT/runs

stage preflight 45 $PY benchmarks/gpu_smoke.py preflight --device "$DEVICE" --out "$OUT/preflight.json"
stage fixtures 30 $PY benchmarks/gpu_smoke.py fixtures --out "$DATA"
if [ "$DEVICE" = cpu ]; then skip cuda_tests "no GPU"; else
    stage cuda_tests 75 $PY -m pytest -q -p no:cacheprovider tests/test_cuda.py
fi
train_cfg "$RUNS/bf16.toml" bf16
stage train_bf16 45 $CLI train --data "$DATA" --config "$RUNS/bf16.toml" --out "$RUNS/bf16" --device "$DEVICE" --quiet
if [ "$DEVICE" = cpu ]; then skip train_fp16 "fp16 autocast trains on CUDA only"; else
    train_cfg "$RUNS/fp16.toml" fp16
    stage train_fp16 45 $CLI train --data "$DATA" --config "$RUNS/fp16.toml" --out "$RUNS/fp16" --device "$DEVICE" --quiet
fi
stage resume 30 $CLI train --data "$DATA" --out "$RUNS/bf16" --device "$DEVICE" --resume --quiet
stage eval 30 $PY benchmarks/gpu_smoke.py eval --device "$DEVICE" --out "$RUNS/bf16"
DDP_DEVICE=$DEVICE; [ "$DEVICE" = cuda ] && DDP_DEVICE=cuda:0
train_cfg "$RUNS/ddp.toml" fp32
stage ddp 60 $PY -m torch.distributed.run --standalone --nproc_per_node 2 -m pctp_sumo.cli train --data "$DATA" --config "$RUNS/ddp.toml" --out "$RUNS/ddp" --device "$DDP_DEVICE" --quiet
if [ "$DEVICE" = cpu ]; then
    stage probe 40 $PY benchmarks/gpu_smoke.py probe --device cpu --preset tiny --batch 2 --agents 8 --polygons 12 --steps 1 --out "$OUT/probe.json"
else
    stage probe 75 $PY benchmarks/gpu_smoke.py probe --device "$DEVICE" --preset paper --batch 32 --steps 10 --out "$OUT/probe.json"
fi
if [ "$DEVICE" = cpu ]; then skip compile "inductor's C++ build takes minutes on a CPU"; else
    train_cfg "$RUNS/compile.toml" fp32 'compile = true'
    stage compile 60 $CLI train --data "$DATA" --config "$RUNS/compile.toml" --out "$RUNS/compile" --device "$DEVICE" --quiet
fi
$PY benchmarks/gpu_smoke.py summary --out "$OUT" > /dev/null
echo "summary: $OUT/summary.json"
exit $FAILED
