#!/usr/bin/env bash
# Every GPU check of warpdem in one call (for a machine with a CUDA device; about 10 minutes):
#   bash studies/benchmarks/gpu_session.sh [OUT]
# 1. the CUDA tests (verification on the GPU, batched worlds vs separate runs),
# 2. warpdem bench on cuda (stalk pile, sphere piles),
# 3. the benchmark study's scaling series on cuda up to 1e7 spheres (no LIGGGHTS: it is a CPU code),
# 4. the paper's whole Box-Behnken design at paper fidelity as one batched run, with its wall time;
# 5. the paper's 12 Plackett-Burman runs at paper fidelity beside EDEM's (pb_paper.py, one batch).
# Everything lands in OUT (default out/gpu_session); nvidia-smi is recorded first.
# GPU_SESSION_SHORT=1: steps 1-2 only (about 3 minutes), for a lease that the installation's calls
# already used part of.
#
# The lent machine has no warp-lang, usd-core, trimesh or pyDOE3 and no network, and a call carries at
# most 64 MiB: prepare the wheels here with studies/benchmarks/gpu_carry.sh (3 chunks), carry one a
# call, and in the last one: bash studies/benchmarks/gpu_install.sh && . /tmp/site/env.sh && bash
# studies/benchmarks/gpu_session.sh "$OUT/gpu" (OUT: the tool's folder that comes back).
set -uo pipefail
cd "$(dirname "$0")/../.."
OUT=${1:-out/gpu_session}
mkdir -p "$OUT"
nvidia-smi > "$OUT/nvidia-smi.txt" 2>&1 || true
python -m pytest -q tests/test_cuda.py 2>&1 | tee "$OUT/test_cuda.txt"
warpdem verify --device cuda 2>&1 | tail -3 | tee "$OUT/verify.txt"
warpdem bench --device cuda --json > "$OUT/bench.json" 2> "$OUT/bench.err"; tail -c 2000 "$OUT/bench.json"
[ "${GPU_SESSION_SHORT:-0}" = 1 ] && exit 0
python studies/benchmarks/benchmark.py --no-liggghts --device cuda --out "$OUT/benchmark" 2>&1 | tail -25
python studies/benchmarks/bbd_batched.py --fidelity paper --device cuda --check-separate 2 \
    --out "$OUT/bbd_paper" 2>&1 | tail -25
python studies/benchmarks/pb_paper.py --fidelity paper --device cuda --batched \
    --out "$OUT/pb_paper" 2>&1 | tail -25
