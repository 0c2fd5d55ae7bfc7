#!/usr/bin/env bash
# Install SISPO Studio for the current user: a venv, the `sispo` command and the desktop entry.
#
#   packaging/install.sh [--from WHEEL|SDIST|SOURCE_DIR] [--prefix DIR] [--bin-dir DIR]
#                        [--reuse-site-packages VENV] [--system-deps] [--no-desktop]
#
#   --from       what to install (default: the source tree this script is in; `make dist` builds a wheel)
#   --prefix     where the venv goes (default ${XDG_DATA_HOME:-~/.local/share}/sispo-studio)
#   --bin-dir    where the `sispo` link goes (default ~/.local/bin)
#   --reuse-site-packages VENV
#                offline install: use the packages of an existing SISPO Studio venv instead of
#                downloading them (the new venv reads VENV's site-packages through a .pth file)
#   --system-deps  install the Debian 12 system packages first (packaging/sysdeps.sh; needs root or sudo)
#   --no-desktop   skip the desktop entry, icon and .sispo MIME type (packaging/install-desktop.sh)
#
# Why a venv and not a self-contained bundle: see docs/packaging.md (bpy is an 820 MB CPython 3.11
# extension with its own data tree, and render workers are separate Python processes).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source_dir="$(cd "$here/.." && pwd)"
from="$source_dir"
prefix="${XDG_DATA_HOME:-$HOME/.local/share}/sispo-studio"
bin_dir="$HOME/.local/bin"
reuse=""
system_deps=0
desktop=1
while [ $# -gt 0 ]; do
  case "$1" in
    --from) from="$2"; shift 2 ;;
    --prefix) prefix="$2"; shift 2 ;;
    --bin-dir) bin_dir="$2"; shift 2 ;;
    --reuse-site-packages) reuse="$2"; shift 2 ;;
    --system-deps) system_deps=1; shift ;;
    --no-desktop) desktop=0; shift ;;
    -h|--help) sed -n '2,19p' "$0"; exit 0 ;;
    *) echo "install: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
if [ "$system_deps" -eq 1 ]; then bash "$here/sysdeps.sh"; fi
python="${PYTHON:-python3.11}"
if ! command -v "$python" >/dev/null; then
  echo "install: $python not found (SISPO Studio needs Python 3.11 for bpy); run with --system-deps or install it" >&2
  exit 2
fi
if [ ! -e "$from" ]; then echo "install: --from $from does not exist" >&2; exit 2; fi
venv="$prefix/venv"
mkdir -p "$prefix"
"$python" -m venv "$venv"
pip=("$venv/bin/python" -m pip install -q --disable-pip-version-check)
if [ -n "$reuse" ]; then
  site="$("$reuse/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
  own="$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
  echo "$site" > "$own/sispo-reused-site-packages.pth"
  "${pip[@]}" --no-deps --no-index --no-build-isolation --force-reinstall "$from"
else
  lock="$source_dir/requirements.lock"
  "${pip[@]}" --upgrade "pip==26.3"
  if [ -f "$lock" ]; then "${pip[@]}" -r "$lock"; fi
  "${pip[@]}" "$from"
fi
mkdir -p "$bin_dir"
ln -sfn "$venv/bin/sispo" "$bin_dir/sispo"
"$bin_dir/sispo" --version
if [ "$desktop" -eq 1 ]; then bash "$here/install-desktop.sh" --sispo "$venv/bin/sispo"; fi
case ":$PATH:" in *":$bin_dir:"*) ;; *) echo "note: add $bin_dir to PATH to run sispo from anywhere" ;; esac
echo "SISPO Studio installed in $venv; try: sispo examples && sispo --batch sispo-examples/quick.sispo"
