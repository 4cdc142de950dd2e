#!/usr/bin/env bash
# The GPU benchmark in one command, capped at 8 minutes (docs/BENCHMARKS.md, "GPU").
#
#   bash benchmarks/bench_gpu.sh                 # on a CUDA machine: frames/s at 16-512 envs,
#                                                # end to end heard (warm) and unheard (cold)
#                                                # at 64-512 with the simulator's share
#   bash benchmarks/bench_gpu.sh --device cpu --dry-run   # check it works anywhere (seconds)
#
# Any other argument goes to bench_gpu.py (--envs, --e2e-envs, --prewarmed, --fusion, --json);
# --json is written after every row, so a run cut short by the cap keeps what it measured.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-$([ -x .venv/bin/python ] && echo .venv/bin/python || echo python3)}
exec timeout 480 "$PYTHON" benchmarks/bench_gpu.py "$@"
