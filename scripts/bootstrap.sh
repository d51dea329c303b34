#!/usr/bin/env bash
# Create .venv/ (Python 3.12) when missing and install bimanual with pinned dependencies.
# Re-running is cheap: it reinstalls only when pyproject.toml or the constraints changed.
set -euo pipefail
cd "$(dirname "$0")/.."

find_python() {
  if [[ -n "${PYTHON:-}" ]]; then echo "$PYTHON"; return; fi
  for cand in python3.12 "$(command -v pyenv >/dev/null 2>&1 && pyenv root)/versions/"3.12*/bin/python3.12 \
              /root/.pyenv/versions/3.12*/bin/python3.12 /usr/bin/python3.12; do
    if [[ -n "$cand" ]] && "$cand" -c 'import sys; assert sys.version_info[:2] == (3, 12)' >/dev/null 2>&1; then
      echo "$cand"; return
    fi
  done
  echo "error: Python 3.12 not found (lerobot 0.6 needs it); set PYTHON=/path/to/python3.12" >&2
  exit 1
}

# MuJoCo renders headless through EGL (Mesa); install it when missing and we are allowed to.
if ! ldconfig -p 2>/dev/null | grep -q "libEGL.so.1"; then
  if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libgl1-mesa-dri >/dev/null
  else
    echo "warning: libEGL not found; install Mesa EGL (e.g. apt-get install libegl1 libgl1-mesa-dri) to render" >&2
  fi
fi

if [[ ! -x .venv/bin/python ]]; then
  "$(find_python)" -m venv .venv
  .venv/bin/python -m pip install -q --upgrade pip
fi

stamp=.venv/.bimanual-install-stamp
want=$(cat pyproject.toml scripts/constraints.txt bimanual/plugins/*/pyproject.toml | sha256sum | cut -d' ' -f1)
if [[ ! -f $stamp || "$(cat "$stamp")" != "$want" ]]; then
  echo "installing bimanual into .venv (first time: a few minutes) ..."
  # pip 26 re-prints the build backend's warnings; setuptools' "Editable installation." notice (one per
  # editable package, a boxed paragraph each) is information only.
  PYTHONWARNINGS="ignore:Editable installation:UserWarning" \
    .venv/bin/python -m pip install -q -c scripts/constraints.txt -e ".[test,bench,ray]" \
    -e bimanual/plugins/lerobot_env_bimanual -e bimanual/plugins/lerobot_policy_bimanual
  echo "$want" > "$stamp"
fi

# torchcodec (lerobot's default video decoder) needs FFmpeg's shared libraries; without them stock
# LeRobotDataset warns and falls back to pyav. Installed with apt-get when run as root (silent if present).
bash scripts/ffmpeg_for_torchcodec.sh .venv || echo "warning: FFmpeg check for torchcodec failed" >&2
