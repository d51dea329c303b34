#!/usr/bin/env bash
# The main job on a small default, end to end on a CPU in minutes:
#   record cube-transfer demos -> train ACT (state mode) -> evaluate it and the scripted expert -> report.
# Knobs (environment variables): EPISODES (demos, default 50), STEPS (training steps, default 3000, the
# preset configs/train/cube_transfer_act_quick.yaml), EVAL_EPISODES (default 50), OUT (default
# outputs/quickstart). Re-running appends demos with new seeds and trains a new run.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE="${HF_HUB_OFFLINE:-1}"
EPISODES="${EPISODES:-50}" STEPS="${STEPS:-3000}" EVAL_EPISODES="${EVAL_EPISODES:-50}"
OUT="${OUT:-outputs/quickstart}"
DATA=datasets/local/cube_transfer_state
bin=.venv/bin
start=$SECONDS
stage() { echo "== $1 ($(( SECONDS - start )) s so far)"; }

stage "1/5 record $EPISODES cube-transfer demos (state only) into $DATA"
"$bin/bimanual-record" --task cube_transfer --episodes "$EPISODES" --workers 2 --cameras none \
  --repo-id local/cube_transfer_state --root "$DATA"

run="$OUT/train_act_$(date +%Y%m%d-%H%M%S)"
stage "2/5 train ACT (configs/train/cube_transfer_act_quick.yaml, $STEPS steps) into $run"
"$bin/bimanual-train" --config configs/train/cube_transfer_act_quick.yaml \
  --dataset.repo_id=local/cube_transfer_state --dataset.root="$DATA" --output_dir="$run" --steps="$STEPS"

stage "3/5 evaluate the policy on $EVAL_EPISODES episodes (seeds from 1000000)"
"$bin/bimanual-eval" --policy.path="$run" --n_episodes "$EVAL_EPISODES" --batch_size 10 \
  --output_dir "$run/eval"

stage "4/5 the scripted expert on the same seeds (the report's baseline row)"
if [[ ! -f "$OUT/expert_${EVAL_EPISODES}ep/eval_info.json" ]]; then
  "$bin/bimanual-eval" --expert --task cube_transfer --n_episodes "$EVAL_EPISODES" --batch_size 10 \
    --output_dir "$OUT/expert_${EVAL_EPISODES}ep"
fi

stage "5/5 report over every evaluation under $OUT"
"$bin/bimanual-report" "$OUT" --output_dir "$OUT/report"
echo "done in $(( SECONDS - start )) s:"
echo "  report:   $OUT/report/report.html (or report.md)"
echo "  policy:   $run/eval/eval_info.json, rollout videos in $run/eval/videos"
echo "  demos:    $DATA (load: LeRobotDataset('local/cube_transfer_state', root='$DATA'))"
