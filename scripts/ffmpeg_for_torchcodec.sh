#!/usr/bin/env bash
# Make torchcodec (lerobot's default video decoder) loadable: it links against the system's FFmpeg
# shared libraries (one build per FFmpeg major version, 4 to 8) and, without them, stock
# LeRobotDataset prints "'torchcodec' is installed but cannot be loaded" and falls back to pyav.
#
# Usage: scripts/ffmpeg_for_torchcodec.sh [VENV]   (default .venv). Silent when torchcodec can load.
# As root with apt-get: installs the Debian packages of the newest FFmpeg that torchcodec has a build
# for and the distribution ships (bookworm: FFmpeg 5.1, libavutil57 ...). Otherwise prints one line.
set -euo pipefail
venv=${1:-.venv}
tc_dir=$(echo "$venv"/lib/python3*/site-packages/torchcodec)
[[ -d $tc_dir ]] || exit 0  # torchcodec not installed: nothing to do

# The FFmpeg sonames one torchcodec core library needs, each with "ok" or "missing":
# "libavutil.so.57 missing".
ffmpeg_sonames() {
  ldd "$1" 2>/dev/null | awk '$1 ~ /^lib(av|sw)[a-z]+\.so\.[0-9]+$/ {print $1, ($3 == "not" ? "missing" : "ok")}'
}

# newest FFmpeg build first: libtorchcodec_core8.so ... libtorchcodec_core4.so
cores=$(ls "$tc_dir"/libtorchcodec_core[0-9]*.so 2>/dev/null | sort -V -r || true)
[[ -n $cores ]] || exit 0
for core in $cores; do
  if ! ffmpeg_sonames "$core" | grep -q " missing$"; then
    exit 0  # every FFmpeg library of this build resolves: torchcodec loads
  fi
done

why="torchcodec finds no FFmpeg 4-8 shared libraries, so lerobot decodes videos with pyav"
if [[ $(id -u) -ne 0 ]] || ! command -v apt-get >/dev/null; then
  echo "note: $why (install FFmpeg 4-8's shared libraries, libavcodec and the others, to use it)" >&2
  exit 0
fi
apt-get update -qq >/dev/null 2>&1 || true  # offline: the cached package lists may still do
# Debian names each library's package after its soname: libavcodec.so.59 -> libavcodec59.
for core in $cores; do
  pkgs=$(ffmpeg_sonames "$core" | awk '{split($1, p, ".so."); print p[1] p[2]}' | sort -u | xargs)
  [[ -n $pkgs ]] || continue
  missing=0
  for pkg in $pkgs; do
    cand=$(apt-cache policy "$pkg" 2>/dev/null | awk '/Candidate:/ {print $2}')
    if [[ -z $cand || $cand == "(none)" ]]; then missing=1; break; fi
  done
  if [[ $missing -eq 0 ]]; then
    echo "installing FFmpeg libraries for torchcodec: $pkgs"
    # shellcheck disable=SC2086  # the package list is meant to split
    if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $pkgs \
        >/dev/null 2>&1; then
      echo "warning: apt-get install $pkgs failed; $why" >&2
    fi
    exit 0
  fi
done
echo "note: $why (this distribution packages no FFmpeg 4-8 that torchcodec has a build for)" >&2
