#!/usr/bin/env bash
# The main job on a small default, end to end on a CPU in minutes:
#   record cube-transfer demos -> train ACT (state mode) -> evaluate -> report.
# Knobs (environment variables): EPISODES (demos, default 20), STEPS (training steps, default 600),
# EVAL_EPISODES (default 20), OUT (default outputs/quickstart). Re-running appends demos and retrains.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE="${HF_HUB_OFFLINE:-1}"
EPISODES="${EPISODES:-20}" STEPS="${STEPS:-2000}" EVAL_EPISODES="${EVAL_EPISODES:-20}"
OUT="${OUT:-outputs/quickstart}"
DATA=datasets/local/cube_transfer_state
bin=.venv/bin

echo "== 1/4 record $EPISODES cube-transfer demos (state only) into $DATA"
"$bin/bimanual-record" --task cube_transfer --episodes "$EPISODES" --workers 2 --cameras none \
  --repo-id local/cube_transfer_state --root "$DATA"

run="$OUT/train_act_$(date +%Y%m%d-%H%M%S)"
echo "== 2/4 train ACT (configs/train/cube_transfer_act.yaml, $STEPS steps) into $run"
"$bin/bimanual-train" --config configs/train/cube_transfer_act.yaml \
  --dataset.repo_id=local/cube_transfer_state --dataset.root="$DATA" --output_dir="$run" --steps="$STEPS"

echo "== 3/4 evaluate on $EVAL_EPISODES episodes (seeds from 1000000)"
"$bin/bimanual-eval" --policy.path="$run" --n_episodes "$EVAL_EPISODES" --batch_size 10 \
  --output_dir "$run/eval"

echo "== 4/4 report over every evaluation under $OUT"
"$bin/bimanual-report" "$OUT" --output_dir "$OUT/report"
echo "done: open $OUT/report/report.html (or report.md); videos in $run/eval/videos"
