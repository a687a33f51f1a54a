#!/usr/bin/env bash
# Idempotent set-up on a fresh machine: the system libraries offscreen rendering needs (EGL + Mesa's software
# rasteriser), a Python 3.12 virtual environment in .venv, and this package with its test extras.
set -euo pipefail
cd "$(dirname "$0")/.."

if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  missing=""
  for pkg in libegl1 libgl1 libgles2 libegl-mesa0 libgl1-mesa-dri; do
    dpkg -s "$pkg" >/dev/null 2>&1 || missing="$missing $pkg"
  done
  if [ -n "$missing" ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing
  fi
  # FFmpeg's libraries let torchcodec decode dataset videos (2.7x faster than the PyAV fallback here);
  # optional: without them LeRobot falls back to PyAV and everything still works.
  if ! dpkg -s ffmpeg >/dev/null 2>&1; then
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq ffmpeg) >/dev/null 2>&1 \
      || echo "setup: could not install ffmpeg; LeRobot will decode videos with PyAV" >&2
  fi
fi

if [ ! -x .venv/bin/python ]; then
  # LeRobot 0.6 needs Python >= 3.12; the machine's default python3 is 3.11, so look for 3.12 first.
  py=""
  for candidate in "$(pyenv root 2>/dev/null)"/versions/3.12*/bin/python3.12 python3.12; do
    # pyenv's shim answers `command -v` even when 3.12 is not selected, so try running each candidate.
    if "$candidate" -c "import sys; assert sys.version_info[:2] == (3, 12)" >/dev/null 2>&1; then
      py="$candidate"
      break
    fi
  done
  if [ -z "$py" ] && command -v pyenv >/dev/null 2>&1; then
    pyenv install -s 3.12 && py="$(pyenv root)/versions/$(pyenv latest 3.12)/bin/python3.12"
  fi
  [ -n "$py" ] || { echo "setup: Python 3.12 not found (install it, e.g. 'pyenv install 3.12')" >&2; exit 1; }
  "$py" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
