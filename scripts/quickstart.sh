#!/usr/bin/env bash
# The main job on a small default: record a few cube-transfer demos into datasets/ and say how to load them.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE="${HF_HUB_OFFLINE:-1}"
.venv/bin/bimanual-record --task cube_transfer --episodes "${EPISODES:-4}" --workers 2 \
  --repo-id local/cube_transfer --root datasets/local/cube_transfer --image-size 240x320 "$@"
