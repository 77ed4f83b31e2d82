#!/usr/bin/env bash
# Create or update the project's virtual environment (idempotent; fast when nothing changed).
#
#   bash scripts/setup.sh          # .venv next to this repository
#   HYDRO_VENV=/path bash scripts/setup.sh
#
# 1. creates the venv with python3.11 (override with PYTHON=...),
# 2. installs the pinned requirements.txt,
# 3. installs the six hydro_* packages and the example controller (examples/) editable
#    (console scripts on the venv's bin/) and registers them in the venv's ament index
#    (share/ament_index, share/<pkg>/package.xml), which setuptools' editable installs leave
#    out (scripts/link_data_files.py),
# 4. marks the venv COLCON_IGNORE so that `colcon build` at the top level skips it.
# Steps 2-3 are skipped while requirements.txt and the packages' metadata are unchanged.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${HYDRO_VENV:-$root/.venv}"
python="${PYTHON:-python3.11}"
# package folders; a package's name is its folder's
packages=(hydro_msgs_py hydro_node_common hydro_plant hydro_observer hydro_controller hydro_bringup
          examples/pi_servo_controller)
scripts=(hydro_plant_node hydro_observer_node hydro_controller_node hydro pi_servo_controller_node)

cd "$root"

if [ ! -x "$venv/bin/python" ]; then
  echo "setup: creating $venv with $python"
  "$python" -m venv "$venv"
fi
version="$("$venv/bin/python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
if [ "$version" != "3.11" ]; then
  echo "setup: $venv has Python $version; hydro-rig needs 3.11 (remove it, or set PYTHON)" >&2
  exit 1
fi
touch "$venv/COLCON_IGNORE"

inputs=(requirements.txt scripts/setup.sh scripts/link_data_files.py)
for pkg in "${packages[@]}"; do
  inputs+=("$pkg/setup.py" "$pkg/setup.cfg" "$pkg/package.xml")
done
# config/'s file names too: hydro_bringup installs config/*.yaml (a new scenario is linked in).
want="$( (cat "${inputs[@]}"; ls config) | sha256sum | cut -d' ' -f1) $root"
stamp="$venv/.hydro-setup-stamp"

installed=1
for exe in "${scripts[@]}"; do
  [ -x "$venv/bin/$exe" ] || installed=0
done
for pkg in "${packages[@]}"; do
  [ -e "$venv/share/ament_index/resource_index/packages/$(basename "$pkg")" ] || installed=0
done

if [ "$installed" = 1 ] && [ "$(cat "$stamp" 2>/dev/null)" = "$want" ]; then
  echo "setup: $venv is up to date"
  exit 0
fi

pip=("$venv/bin/python" -m pip --disable-pip-version-check)
echo "setup: installing requirements.txt"
"${pip[@]}" install --quiet -r requirements.txt
editables=()
for pkg in "${packages[@]}"; do
  editables+=(-e "./$pkg")
done
echo "setup: installing ${packages[*]} (editable)"
# --use-pep517: never the legacy `setup.py develop`, which would honour setup.cfg's
#   [develop] script_dir and put the console scripts in lib/<pkg>/ instead of bin/.
# editable_mode=compat: a .pth path entry instead of an import hook, so that the top-level
#   hydro_* folders (no __init__.py) cannot shadow the packages when run from the repo root.
"${pip[@]}" install --quiet --no-build-isolation --use-pep517 \
  --config-settings editable_mode=compat "${editables[@]}"
"$venv/bin/python" scripts/link_data_files.py --prefix "$venv" "${packages[@]}"
echo "$want" > "$stamp"
echo "setup: done"
