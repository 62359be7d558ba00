#!/usr/bin/env bash
# The CPU evaluations every committed teacher gets (16 robots x 10 s, friction 0.85, the eval's defaults),
# written as bench/results/<TAG>_<name>_cpu.{json,png}; about 20 minutes on the 2-core CPU:
#   flat              auto gait, 1-5 m/s
#   rough             noise level 10 (+-6 cm), 1 and 2 m/s
#   obst              the 7 obstacle types at levels 2, 4, 6, 2 m/s (the scorecard's success: tools.eval_compare)
#   gait_modes_obst   hurdle, high step, gap at levels 4 and 6: auto / forced trot / forced bound (Fig. 6C)
#   tau_dec_high_step decoder torque x0 and x1 on high steps 2-5 (Fig. S8)
#   bound_trend       the 7 types at levels 3 and 6, 1-4 m/s, 5 s (Fig. 6B)
# Usage: bash tools/cpu_evals.sh POLICY TAG [NAME...]   (NAME: a subset of the above, default all)
# e.g.   bash tools/cpu_evals.sh pretrained/teacher_gpu_gd75/teacher_policy.pt eval_teacher_gpu_gd75_it6141
#        python -m tools.eval_compare bench/results/eval_teacher_gpu_gd75_it{5080,6141}_obst_cpu.json
set -euo pipefail
[ $# -ge 2 ] || { sed -n 2,13p "$0"; exit 2; }
policy=$1 tag=$2; shift 2
[ -f "$policy" ] || { echo "cpu_evals: no policy file $policy" >&2; exit 2; }
cd "$(git rev-parse --show-toplevel)"
python -c "import torch, warp" 2>/dev/null || { echo "cpu_evals: this python ($(command -v python)) lacks torch or warp: activate the README's venv (. .venv/bin/activate)" >&2; exit 2; }
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT
types=($(python -c "from apt_warp.eval.scorecard import OBSTACLE_TYPES as t; print(*t)"))  # the card's 7 types
declare -A set=(
  [flat]="--speeds 1 2 3 4 5"
  [rough]="--terrain rough --levels 10 --speeds 1 2"
  [obst]="--terrain ${types[*]} --levels 2 4 6 --speeds 2"
  [gait_modes_obst]="--terrain hurdle high_step gap --levels 4 6 --speeds 2 --gaits auto trot bound"
  [tau_dec_high_step]="--terrain high_step --levels 2 3 4 5 --speeds 2 --tau-dec-scales 0 1"
  [bound_trend]="--terrain ${types[*]} --levels 3 6 --speeds 1 2 3 4 --duration 5"
)
names=("$@"); [ ${#names[@]} -gt 0 ] || names=(flat rough obst gait_modes_obst tau_dec_high_step bound_trend)
for name in "${names[@]}"; do
  [ -n "${set[$name]:-}" ] || { echo "cpu_evals: unknown set $name (one of ${!set[*]})" >&2; exit 2; }
done
for name in "${names[@]}"; do
  # argparse keeps the last of a repeated flag: the set's own --duration / --tau-dec-scales come last and win
  python train.py --task eval --checkpoint "$policy" --num-envs 16 --no-progress --duration 10 --tau-dec-scales 1 \
    ${set[$name]} --out "$work/$name" > "$work/$name.log" 2>&1 || { tail -20 "$work/$name.log" >&2; exit 1; }
  cp "$work/$name/eval.json" "bench/results/${tag}_${name}_cpu.json"
  cp "$work/$name/eval.png" "bench/results/${tag}_${name}_cpu.png"
  echo "$name done $(date +%T): bench/results/${tag}_${name}_cpu.json"
done
