#!/usr/bin/env bash
# Install what the tests need (into .venv/, created when missing) and run the default test suite.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -m slow` for the long tests. Two test processes
# (pytest-xdist): most tests wait on CLI subprocesses that use one core each, so two of them fill a 2-core
# machine (measured: 504 s against 849 s in one process, idle); `-n 0` runs it in one, `-n 8` on more cores.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
export MUJOCO_GL=egl HF_HUB_OFFLINE=1
exec .venv/bin/python -m pytest -q -n 2 "$@"
