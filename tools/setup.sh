#!/usr/bin/env bash
# Creates .venv from nothing and installs what a command needs; safe to run again (it only does
# what is missing). `tools/setup.sh` (make demo): the Debian library open3d links against, then the
# package. `tools/setup.sh --test` (make test): also the test tools and Debian's Chromium for the
# dashboard's browser test. apt and pip write to one log file; each step is one line, and on a
# failure the log's path and its last lines are printed.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
LOG=${GAZETEACH_SETUP_LOG:-$PWD/setup.log}
WITH_TEST=0
[ "${1:-}" = "--test" ] && WITH_TEST=1

step() {   # step "what it does" command...: one line, the output into $LOG
  local what=$1; shift
  printf '[setup] %s ... ' "$what"
  local t0=$SECONDS
  if { echo "=== $(date -Is) $what: $*"; "$@"; } >>"$LOG" 2>&1; then
    echo "done ($((SECONDS - t0)) s)"
  else
    echo "FAILED"
    echo "[setup] the full log is $LOG; its last lines:" >&2
    tail -n 25 "$LOG" >&2
    exit 1
  fi
}

apt_install() {   # apt_install PACKAGE "why": as root, quietly; otherwise say what to run
  if [ "$(id -u)" = "0" ]; then
    step "installing the Debian package $1 ($2)" \
      env DEBIAN_FRONTEND=noninteractive sh -c "apt-get update -qq && apt-get install -y -qq --no-install-recommends $1"
  else
    echo "[setup] $2 needs the Debian package $1, which is missing. Run:" >&2
    echo "    sudo apt-get update && sudo apt-get install -y $1" >&2
    return 1
  fi
}

# open3d's wheel links libusb-1.0.so.0, which Debian ships in libusb-1.0-0.
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  apt_install libusb-1.0-0 "open3d" || exit 1
fi

# Only the tests drive a browser (Playwright on Debian's Chromium, no downloaded browser).
if [ "$WITH_TEST" = "1" ] && [ ! -x /usr/bin/chromium ] && [ "${GAZETEACH_NO_CHROMIUM:-0}" != "1" ]; then
  apt_install chromium "the dashboard's browser test" || echo "[setup] note: without it that test fails" >&2
fi

if [ ! -x "$VENV/bin/python" ]; then
  step "creating $VENV" "$PYTHON" -m venv "$VENV"
fi
stamp="$VENV/.gazeteach-installed"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ constraints.txt -nt "$stamp" ]; then
  echo "[setup] first run: pip installs torch (its CUDA build), open3d, Rerun and the rest: about 8.3 GB in $VENV, 2 minutes on a 2-core machine with a local package mirror (measured), longer over the internet"
  # a full disk fails pip's install half way with "No space left on device": say so first (df's
  # available kB on the venv's filesystem and on pip's temporary one; the venv takes 8.3 GB)
  for d in "$VENV" "${TMPDIR:-/tmp}"; do
    free_kb=$(df -Pk "$d" 2>/dev/null | awk 'NR == 2 {print $4}')
    if [ -n "$free_kb" ] && [ "$free_kb" -lt $((12 * 1024 * 1024)) ]; then
      echo "[setup] warning: $((free_kb / 1024 / 1024)) GB free where $d is; the install needs about 8.3 GB in $VENV and pip unpacks its wheels under ${TMPDIR:-/tmp} (12 GB is safe): free some space, or set TMPDIR to a roomier disk" >&2
    fi
  done
  step "upgrading pip" "$VENV/bin/python" -m pip install -q --upgrade pip
  # the contrib build of OpenCV replaces the plain one (both install the same cv2 package; an old
  # venv may hold the plain one, which would shadow the contrib modules)
  if "$VENV/bin/python" -m pip show -q opencv-python-headless >/dev/null 2>&1; then
    step "removing the plain OpenCV build" sh -c "'$VENV/bin/python' -m pip uninstall -y -q opencv-python-headless; \
      '$VENV/bin/python' -m pip uninstall -y -q opencv-contrib-python-headless || true"
  fi
  # constraints.txt pins every package to one version: the same floats, so the same figures, in every clone
  step "installing gazeteach and its dependencies into $VENV" "$VENV/bin/python" -m pip install -q -c constraints.txt -e .
  touch "$stamp"
  rm -f "$VENV/.gazeteach-test-installed"
fi
tstamp="$VENV/.gazeteach-test-installed"
if [ "$WITH_TEST" = "1" ] && [ ! -f "$tstamp" ]; then
  step "installing the test tools (pytest, playwright, hypothesis, ruff, import-linter)" "$VENV/bin/python" -m pip install -q -c constraints.txt -e '.[test]'
  touch "$tstamp"
fi
