#!/usr/bin/env bash
# Install the Debian 12 system packages SISPO Studio needs (idempotent: only missing ones are installed).
# Python 3.11 + venv; Xvfb for GUI tests; Mesa EGL/GL (llvmpipe) for moderngl and VTK; the X/xcb libraries
# that Qt's xcb platform plugin and Blender's bpy module load.
# shared-mime-info and desktop-file-utils: the desktop entry and the .sispo MIME type (packaging/install-desktop.sh).
set -euo pipefail
PKGS=(
  python3.11 python3.11-venv
  xvfb xauth
  libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri libglx-mesa0 libgles2
  libxkbcommon0 libxkbcommon-x11-0 libxcb-cursor0 libxcb-icccm4 libxcb-image0 libxcb-keysyms1
  libxcb-randr0 libxcb-render-util0 libxcb-shape0 libxcb-xinerama0 libxcb-xkb1 libxcb-xfixes0 libx11-xcb1
  libdbus-1-3 libfontconfig1 fonts-dejavu-core libglib2.0-0
  shared-mime-info desktop-file-utils
  libx11-6 libxrender1 libxi6 libxxf86vm1 libsm6 libice6 libxfixes3 libxrandr2 libxcursor1 libxinerama1
)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
if ! command -v apt-get >/dev/null; then
  echo "sysdeps: apt-get not found; install these yourself: ${missing[*]}" >&2
  exit 1
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "sysdeps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
