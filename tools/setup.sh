#!/usr/bin/env bash
# Creates .venv from nothing: the Debian library open3d links against, then the package.
# Used by `make demo` and `make test`; safe to run again (it only does what is missing).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}

# open3d's wheel links libusb-1.0.so.0, which Debian ships in libusb-1.0-0.
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  if [ "$(id -u)" = "0" ]; then
    echo "[setup] installing the Debian package libusb-1.0-0 (needed by open3d)"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0
  else
    echo "[setup] open3d needs the Debian package libusb-1.0-0, which is missing. Run:" >&2
    echo "    sudo apt-get update && sudo apt-get install -y libusb-1.0-0" >&2
    exit 1
  fi
fi

# The dashboard's browser test drives Debian's Chromium (Playwright, no downloaded browser).
if [ ! -x /usr/bin/chromium ] && [ "${GAZETEACH_NO_CHROMIUM:-0}" != "1" ]; then
  if [ "$(id -u)" = "0" ]; then
    echo "[setup] installing the Debian package chromium (the dashboard's browser test)"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium
  else
    echo "[setup] note: /usr/bin/chromium is missing, so the dashboard's browser test will fail. Run:" >&2
    echo "    sudo apt-get install -y chromium" >&2
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
stamp="$VENV/.gazeteach-installed"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "[setup] installing gazeteach and its dependencies into $VENV (torch is large: a few minutes the first time)"
  "$VENV/bin/python" -m pip install -q --upgrade pip
  # the contrib build of OpenCV replaces the plain one (both install the same cv2 package; an old
  # venv may hold the plain one, which would shadow the contrib modules)
  if "$VENV/bin/python" -m pip show -q opencv-python-headless >/dev/null 2>&1; then
    "$VENV/bin/python" -m pip uninstall -y -q opencv-python-headless
    "$VENV/bin/python" -m pip uninstall -y -q opencv-contrib-python-headless >/dev/null 2>&1 || true
  fi
  "$VENV/bin/python" -m pip install -q -e '.[test]'
  touch "$stamp"
fi
