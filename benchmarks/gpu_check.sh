#!/usr/bin/env bash
# The GPU check, one prepared script for a machine with one NVIDIA GPU, PyTorch with CUDA, pandas,
# pyarrow and pytest, and no network (nothing is installed from an index there):
#   1. the card and the torch build;
#   2. the CUDA tests (tests/test_cuda.py: GPU against CPU, bf16/fp16 autocast, train --device cuda,
#      predict) and the device/precision refusals;
#   3. `paper`-preset training, PCTP and QCNet-style, fp32 / bf16 / fp16, 100 timed steps at batch 32
#      (benchmarks/bench_gpu.py): scenes/s, peak memory, the ratios.
# Needs, made beforehand on a machine with SUMO (the GPU machine has none):
#   pctp-sumo generate --out data/demo
#   python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
#       --platform manylinux_2_17_x86_64 -d .whl orjson==3.13.0   # the one dependency it may lack
# then run from the repository root with data/demo (and .whl) beside it:
#   bash benchmarks/gpu_check.sh            # writes $OUT (default gpu_check/): env, tests, bench logs
# NCCL DDP needs two GPUs (two ranks cannot share one): with one card it is skipped and said so.
set -uo pipefail
OUT=${OUT:-gpu_check}
mkdir -p "$OUT"
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1 PCTP_SUMO_CACHE=${PCTP_SUMO_CACHE:-/tmp/pctp-sumo-cache}
if ! python3 -c "import orjson" 2>/dev/null && ls .whl/orjson-*.whl >/dev/null 2>&1; then
    python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/orjson-*.whl
    export PYTHONPATH=$PYTHONPATH:/tmp/site
fi
{
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
    python3 -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda, torch.cuda.get_device_name(0), 'bf16', torch.cuda.is_bf16_supported(), 'gpus', torch.cuda.device_count())"
} 2>&1 | tee "$OUT/env.txt"
python3 -m pytest -q -p no:cacheprovider tests/test_cuda.py tests/test_train_cli.py tests/test_train_speed.py 2>&1 | tee "$OUT/tests.txt"
tests_rc=${PIPESTATUS[0]}
if [ "$(python3 -c 'import torch; print(torch.cuda.device_count())')" -ge 2 ]; then
    printf 'preset = "small"\n[train]\nepochs = 2\nsteps_per_epoch = 20\n' > /tmp/gpu_ddp.toml
    python3 -m torch.distributed.run --standalone --nproc_per_node=2 -m pctp_sumo.cli train --data data/demo \
        --config /tmp/gpu_ddp.toml --device cuda --out /tmp/gpu_ddp --quiet 2>&1 | tee "$OUT/ddp.txt"
else
    echo "fewer than two GPUs: NCCL DDP not run (two ranks cannot share a card)" | tee "$OUT/ddp.txt"
fi
python3 benchmarks/bench_gpu.py --data data/demo --preset paper --batch 32 --steps 100 2>&1 | tee "$OUT/bench.txt"
bench_rc=${PIPESTATUS[0]}
echo "tests exit $tests_rc, bench exit $bench_rc"
exit $((tests_rc || bench_rc))
