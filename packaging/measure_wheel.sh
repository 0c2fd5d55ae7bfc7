#!/bin/bash
# Build the sdist and wheel of a SISPO Studio source tree, install the wheel into a fresh venv and report the
# wheel size, installed size and build / install times (docs/packaging.md). Offline: the build uses the project
# venv's setuptools (--no-isolation) and the install is --no-deps --no-index, the dependencies read from the
# project venv through a .pth file, so only SISPO Studio itself is measured.
#   usage: packaging/measure_wheel.sh SOURCE_DIR WORK_DIR [PROJECT_PYTHON]
set -euo pipefail
src=$(cd "$1" && pwd); out=$2; py=${3:-.venv/bin/python}
py=$(cd "$(dirname "$py")" && pwd)/$(basename "$py")
rm -rf "$out"; mkdir -p "$out"; cd "$out"
/usr/bin/time -f "build_wall_s=%e build_cpu_s=%U+%S" "$py" -m build --no-isolation --outdir dist "$src" \
  > build.log 2> build.err || { tail -20 build.err; exit 1; }
tail -1 build.err
whl=$(ls dist/*.whl)
echo "wheel_bytes=$(stat -c %s "$whl")"
"$("$py" -c 'import sys; print(sys._base_executable)')" -m venv --without-pip venv
purelib=$(venv/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
"$py" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])" > "$purelib/deps-from-project-venv.pth"
/usr/bin/time -f "install_wall_s=%e install_cpu_s=%U+%S" \
  "$py" -m pip --python venv/bin/python install -q --no-deps --no-index --force-reinstall "$whl"
echo "installed_kB=$(du -sk --exclude=deps-from-project-venv.pth "$purelib" | cut -f1)"
echo "top_level=$(ls "$purelib" | grep -v -e '\.pth$' -e '^__pycache__$' | tr '\n' ' ')"
