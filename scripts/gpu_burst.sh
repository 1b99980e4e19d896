#!/usr/bin/env bash
# A time-boxed training burst on the MuJoCo Warp backend, for a fresh GPU machine.
#
#   bash scripts/gpu_burst.sh MINUTES (--stage NAME | --init-from CHECKPOINT) --out DIR
#        [--device cuda:0] [--num-envs 4096] [--terrain curriculum-stairs]
#        [--bench-sizes 1024,4096,8192] [--bench-steps 30]
#
# 1. installs the project with the warp extra into .venv (scripts/setup.sh --warp: torch from
#    PyPI, CUDA build on Linux x86-64, mujoco-warp, warp-lang);
# 2. trains for MINUTES minutes (experiments/train.py --backend warp --time-budget-min): from a
#    stage of the hybrid recipe (its settings, started from the committed checkpoint of the stage
#    before it) or from CHECKPOINT on --terrain; it stops before an iteration that would end
#    after the budget and writes that iteration's checkpoint;
# 3. leaves in DIR: run/ (the full run: checkpoints with environment state, learning curve,
#    run.json), model_<it>.pt (policy-only checkpoint of the last iteration, for --init-from
#    and export) with run.json, learning_curve.csv and learning_curve.png, train.log,
#    training.txt (iterations, samples, mean samples/s of the burst) and benchmark.txt
#    (experiments/benchmark.py sim --backend warp at --bench-sizes worlds). Export the policy
#    with: python experiments/export.py DIR OUT.
#
# Environment: BURST_PYTHON, an interpreter that already has the project and the warp extra
# (skips step 1; the CPU test uses it with --device cpu).
set -euo pipefail
cd "$(dirname "$0")/.."

fail() { echo "error: $*" >&2; exit 2; }
usage="usage: bash scripts/gpu_burst.sh MINUTES (--stage NAME | --init-from CHECKPOINT) --out DIR [--device D] [--num-envs N] [--terrain T] [--bench-sizes A,B] [--bench-steps S]"

[ $# -ge 1 ] || fail "$usage"
minutes=$1
shift
[[ $minutes =~ ^[0-9]+([.][0-9]+)?$ ]] && [[ ! $minutes =~ ^0+([.]0+)?$ ]] \
  || fail "MINUTES must be a positive number of minutes, got '$minutes'"
stage="" init_from="" out="" device="cuda:0" num_envs=4096 terrain="curriculum-stairs"
bench_sizes="1024,4096,8192" bench_steps=30
while [ $# -gt 0 ]; do
  [ $# -ge 2 ] || fail "$1 needs a value"
  case "$1" in
    --stage) stage=$2 ;;
    --init-from) init_from=$2 ;;
    --out) out=$2 ;;
    --device) device=$2 ;;
    --num-envs) num_envs=$2 ;;
    --terrain) terrain=$2 ;;
    --bench-sizes) bench_sizes=$2 ;;
    --bench-steps) bench_steps=$2 ;;
    *) fail "unknown option '$1'; $usage" ;;
  esac
  shift 2
done
[ -n "$out" ] || fail "--out DIR is required"
if [ -n "$stage" ] && [ -n "$init_from" ]; then fail "give --stage or --init-from, not both"; fi
[ -n "$stage" ] || [ -n "$init_from" ] || fail "give --stage NAME or --init-from CHECKPOINT"
[ -z "$init_from" ] || [ -f "$init_from" ] || fail "checkpoint '$init_from' not found"
[ ! -e "$out/run" ] || fail "'$out/run' exists already: give a new --out"

if [ -n "${BURST_PYTHON:-}" ]; then
  py=$BURST_PYTHON
else
  bash scripts/setup.sh --warp
  py=.venv/bin/python
fi
"$py" -c "
import sys, warp
warp.init()
if warp.get_device('$device') is None:
    sys.exit('error: Warp device $device is not available')
" || fail "Warp device '$device' is not available"

mkdir -p "$out"
start=$(date +%s)
if [ -n "$stage" ]; then
  start_args=(--stage "$stage")
else
  start_args=(--init-from "$init_from" --terrain "$terrain")
fi
"$py" experiments/train.py "${start_args[@]}" --backend warp --device "$device" \
  --num-envs "$num_envs" --iterations 1000000 --time-budget-min "$minutes" \
  --run-dir "$out/run" 2>&1 | tee "$out/train.log"
echo "training wall time: $(( $(date +%s) - start )) s" | tee -a "$out/train.log"

"$py" - "$out" <<'EOF'
import shutil
import statistics
import sys
from pathlib import Path

from atros_wbc.policy.card import plot_curve, read_curve
from atros_wbc.policy.runner import latest_checkpoint, strip_checkpoint

out = Path(sys.argv[1])
run = out / "run"
checkpoint = latest_checkpoint(run)
policy = strip_checkpoint(checkpoint, out / checkpoint.name)
shutil.copy(run / "learning_curve.csv", out / "learning_curve.csv")
shutil.copy(run / "run.json", out / "run.json")
rows = read_curve(run / "learning_curve.csv")
plot_curve(rows, out / "learning_curve.png", f"Warp burst: {run.name}")
rate = statistics.mean(r["steps_per_s"] for r in rows[1:] or rows)  # the first compiles
lines = [
    f"policy-only checkpoint: {policy}",
    f"iterations: {len(rows)}",
    f"samples: {int(rows[-1]['env_steps'])}",
    f"mean samples/s (iterations after the first): {rate:.0f}",
]
(out / "training.txt").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
EOF

"$py" experiments/benchmark.py sim --backend warp --device "$device" --sizes "$bench_sizes" \
  --steps "$bench_steps" --terrain "$terrain" | tee "$out/benchmark.txt"
echo "burst done: $out"
