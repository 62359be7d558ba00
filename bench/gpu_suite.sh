#!/usr/bin/env bash
# Run benchmark stages on a GPU machine; results land in bench/results/<name>_<card>.json and are
# copied, with the logs, to $OUT (the device tool's folder).
# Usage: bash bench/gpu_suite.sh STAGE [STAGE ...]   stages: sim env perception tvae-bench
set -uo pipefail
export PYTHONPATH="${PYTHONPATH:+$PYTHONPATH:}$(pwd)" PYTHONUNBUFFERED=1
out="${OUT:-/tmp/out}"; mkdir -p "$out"
for stage in "$@"; do
  echo "=== $stage $(date +%T)"
  case "$stage" in
    sim) timeout 420 python bench/sim_throughput.py --device cuda --steps 200 2>&1 | grep -v '^Module' | tee "$out/sim.log" ;;
    env) timeout 420 python bench/env_throughput.py --device cuda --worlds ${ENV_WORLDS:-4096} --steps 100 2>&1 | grep -v '^Module' | tee "$out/env.log" ;;
    perception) timeout 300 python bench/perception_throughput.py --device cuda 2>&1 | tee "$out/perception.log" ;;
    tvae-bench) timeout 300 python bench/tvae_throughput.py --device cuda 2>&1 | tee "$out/tvae_bench.log" ;;
    *) echo "unknown stage $stage" ;;
  esac
  cp bench/results/*_h100*.json bench/results/*_h200*.json "$out/" 2>/dev/null
done
echo "=== done $(date +%T)"
