#!/usr/bin/env bash
# One-mode learning probe: train the flow-matching policy on one behaviour mode's demos of a run
# (split by the hidden labels, as the oracle-BC baseline does) and evaluate it on 20 held-out starts
# of that mode's sub-task env. A diagnostic for the skills: minutes, not hours.
#   scripts/skill_probe.sh SOURCE_RUN MODE NAME [train-policy flags...]
#   EVAL_FLAGS="--execute-horizon 4" scripts/skill_probe.sh runs/skills pick h4 --steps 4000
# Writes runs/probe/<MODE>-<NAME>/ (policy, eval) and prints the success line.
set -euo pipefail
src=$1 mode=$2 name=$3; shift 3
wb=${WORKBENCH:-.venv/bin/workbench}
dir=runs/probe/$mode-$name
mkdir -p "$dir"
if [ ! -e "$dir/demos" ]; then
  .venv/bin/python -c "from workbench.models.baselines.bc import split_demos_by_mode; split_demos_by_mode('$src', ['$mode'])"
  ln -s "$(realpath "$src")/baselines/oracle-bc/$mode/demos" "$dir/demos"
fi
if [ ! -e "$dir/policy/LATEST" ]; then
  $wb train-policy --run-dir "$dir" --no-progress "$@" > "$dir/train.log" 2>&1
fi
$wb eval --run-dir "$dir" --task "$mode" --method single --seeds 1 --episodes "${EPISODES:-20}" \
  --episode-seed-start "${EVAL_SEED:-100000000}" --no-progress --out "$dir/results${TAG:-}.json" ${EVAL_FLAGS:-} 2>&1 | tail -1
