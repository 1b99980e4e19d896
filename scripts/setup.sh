#!/usr/bin/env bash
# Create the project's virtual environment (.venv) and install atros-wbc into it (editable).
#
#   bash scripts/setup.sh          # runtime dependencies
#   bash scripts/setup.sh --test   # plus the test tools (pytest, hypothesis, ruff), the
#                                  # hardware extra (Unitree SDK2 + cyclonedds: the DDS tests)
#                                  # and the warp extra (MuJoCo Warp: the backend parity tests)
#   bash scripts/setup.sh --warp   # runtime dependencies and the MuJoCo Warp backend
#
# Every package is installed from the tested set in constraints.txt (pip constraints: the physics
# and learning stack the results were measured under; refreshed on purpose, see docs/ARCHITECTURE.md
# "Pinned stack"). torch is installed first, so that no other package pulls a (multi-GB CUDA)
# build. On a CPU-only machine without a local wheel, pick the CPU build:
#   TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu bash scripts/setup.sh
# Environment: PYTHON (interpreter, default python3, >= 3.10), VENV (default .venv),
# TORCH_INDEX_URL (optional index for torch only). torch's version is constraints.txt's.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
TORCH_VERSION=$(sed -n "s/^torch==//p" constraints.txt)

extras=""
case "${1:-}" in
  "") ;;
  --test) extras="[test,hardware,warp]" ;;
  --warp) extras="[warp]" ;;
  *) echo "usage: bash scripts/setup.sh [--test | --warp]" >&2; exit 2 ;;
esac

"$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 10))' \
  || { echo "error: $PYTHON is older than Python 3.10" >&2; exit 1; }
[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"

pip_install() {
  # pip's notes about missing local index folders are noise; everything else is shown.
  "$VENV/bin/python" -m pip install --quiet "$@" 2>&1 | { grep -v "^WARNING: Location '" || true; }
}

if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
  echo "installing torch==$TORCH_VERSION ..."
  pip_install ${TORCH_INDEX_URL:+--index-url "$TORCH_INDEX_URL"} "torch==$TORCH_VERSION"
fi
echo "installing atros-wbc$extras (constraints.txt) ..."
pip_install -c constraints.txt -e ".$extras"
# offscreen video (play.py --video, compare.py --video, their tests) needs system GL libraries:
# --test installs them where it can (root on Debian/Ubuntu), otherwise say what to install
if [ "$extras" = "[test,hardware,warp]" ]; then
  bash scripts/install_gl.sh
elif ! "$PYTHON" -c 'import ctypes.util, sys; sys.exit(not (ctypes.util.find_library("EGL") or ctypes.util.find_library("OSMesa")))' 2>/dev/null; then
  bash scripts/install_gl.sh --hint
fi
"$VENV/bin/python" -c "import atros_wbc, mujoco, pinocchio, proxsuite, torch, rsl_rl; print('environment ready:', '$VENV')"
