#!/usr/bin/env bash
# The system GL libraries that MuJoCo's offscreen renderer needs for `play.py --video`,
# `compare.py --video` / `--render` and their tests (README, "Video"):
#   EGL:    libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri (Mesa's llvmpipe: no GPU, no display)
#   OSMesa: libosmesa6 (where the distribution still ships it: newer Mesa dropped OSMesa)
# then MUJOCO_GL=egl (the scripts' default for video) or MUJOCO_GL=osmesa.
#
# As root on Debian/Ubuntu (apt-get): installs them, without recommended packages; a failing
# apt-get fails the script. Anywhere else (not root, no apt-get), or with --hint: prints one
# line saying what to install and exits 0 without changing anything.
set -euo pipefail

EGL_PACKAGES=(libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri)
OPTIONAL_PACKAGES=(libosmesa6)
ALL="${EGL_PACKAGES[*]} ${OPTIONAL_PACKAGES[*]}"

debian_like() {
  [ -r /etc/debian_version ] && return 0
  [ -r /etc/os-release ] && grep -qiE '^(ID|ID_LIKE)=.*(debian|ubuntu)' /etc/os-release
}

if [ "$(uname -s)" != "Linux" ] || ! command -v apt-get >/dev/null 2>&1 || ! debian_like; then
  echo "install_gl.sh: not Debian/Ubuntu: install your system's EGL or OSMesa libraries (Debian/Ubuntu names: $ALL) and set MUJOCO_GL=egl or osmesa for offscreen video"
  exit 0
fi
if [ "$(id -u)" -ne 0 ] || [ "${1:-}" = "--hint" ]; then
  echo "install_gl.sh: nothing installed; for offscreen video run: sudo apt-get install -y --no-install-recommends $ALL (then MUJOCO_GL=egl)"
  exit 0
fi

export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
packages=("${EGL_PACKAGES[@]}")
for package in "${OPTIONAL_PACKAGES[@]}"; do  # only where it is packaged
  if apt-cache show "$package" >/dev/null 2>&1; then
    packages+=("$package")
  fi
done
apt-get install -y -qq --no-install-recommends "${packages[@]}"
echo "install_gl.sh: installed ${packages[*]}: offscreen video with MUJOCO_GL=egl"
