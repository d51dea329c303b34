#!/usr/bin/env bash
# Install what the tests need (into .venv/, created when missing) and run the default test suite.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -m slow` for the long tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
export MUJOCO_GL=egl HF_HUB_OFFLINE=1
exec .venv/bin/python -m pytest -q "$@"
