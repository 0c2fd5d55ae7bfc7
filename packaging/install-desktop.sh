#!/usr/bin/env bash
# Install the SISPO Studio desktop entry, icon and the .sispo MIME type for the current user.
#   packaging/install-desktop.sh [--sispo PATH] [--uninstall]
# Files go to ${XDG_DATA_HOME:-~/.local/share}: applications/, icons/hicolor/scalable/apps/, mime/packages/.
# --sispo: the sispo command the entry starts (default: `command -v sispo`); the desktop and MIME
# databases are updated when update-desktop-database / update-mime-database are installed.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
data="${XDG_DATA_HOME:-$HOME/.local/share}"
sispo=""
uninstall=0
while [ $# -gt 0 ]; do
  case "$1" in
    --sispo) sispo="$2"; shift 2 ;;
    --uninstall) uninstall=1; shift ;;
    -h|--help) sed -n '2,6p' "$0"; exit 0 ;;
    *) echo "install-desktop: unknown argument $1" >&2; exit 2 ;;
  esac
done
apps="$data/applications"; icons="$data/icons/hicolor/scalable/apps"; mime="$data/mime"
refresh() {
  if command -v update-mime-database >/dev/null; then update-mime-database "$mime"; fi
  if command -v update-desktop-database >/dev/null; then update-desktop-database -q "$apps"; fi
  if command -v gtk-update-icon-cache >/dev/null && [ -f "$data/icons/hicolor/index.theme" ]; then
    gtk-update-icon-cache -q -t "$data/icons/hicolor" || true
  fi
}
if [ "$uninstall" -eq 1 ]; then
  rm -f "$apps/sispo-studio.desktop" "$icons/sispo-studio.svg" "$mime/packages/sispo-studio-mime.xml"
  mkdir -p "$apps" "$mime/packages"
  refresh
  echo "removed the SISPO Studio desktop entry from $data"
  exit 0
fi
if [ -z "$sispo" ]; then sispo="$(command -v sispo || true)"; fi
if [ -z "$sispo" ] || [ ! -x "$sispo" ]; then
  echo "install-desktop: no sispo command found; pass --sispo /path/to/venv/bin/sispo" >&2
  exit 2
fi
sispo="$(cd "$(dirname "$sispo")" && pwd)/$(basename "$sispo")"
case "$sispo" in *[[:space:]]*) echo "install-desktop: $sispo contains spaces; install into a path without them" >&2; exit 2 ;; esac
mkdir -p "$apps" "$icons" "$mime/packages"
sed "s|@SISPO@|$sispo|g" "$here/linux/sispo-studio.desktop" > "$apps/sispo-studio.desktop.tmp"
mv "$apps/sispo-studio.desktop.tmp" "$apps/sispo-studio.desktop"
install -m 644 "$here/linux/sispo-studio.svg" "$icons/sispo-studio.svg"
install -m 644 "$here/linux/sispo-studio-mime.xml" "$mime/packages/sispo-studio-mime.xml"
refresh
echo "installed the SISPO Studio desktop entry ($sispo) and the .sispo file type into $data"
