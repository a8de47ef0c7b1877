# Sourced by run_sample.sh and run_tests.sh: create a virtual environment and install sph2vdb into it.
#
#   ensure_venv .venv     3.13   Blender 5.3 (bpy 5.3 exists only for Python 3.13): everything
#   ensure_venv .venv-lts 3.11   Blender 4.5 LTS (bpy 4.5 exists only for Python 3.11): the add-on
#
# pyproject.toml picks the bpy line from the Python version.  Set PYTHON313 / PYTHON311 to use
# a particular interpreter.  A caller that sets VENV_EXTRAS=blender before sourcing this gets
# .venv without the test tools (dask, pytest, ruff): run_sample.sh, which needs none of them.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

# Print the path of a working Python VERSION: on PATH, from pyenv, or from uv.
find_python() {
  local version=$1 candidate
  for candidate in "python$version" \
      "$(pyenv root 2>/dev/null)"/versions/"$version"*/bin/"python$version" \
      "$HOME/.pyenv/versions/$version"*/bin/"python$version" \
      "$(uv python find "$version" 2>/dev/null)"; do
    if [ -n "$candidate" ] && "$candidate" -c 'import venv' >/dev/null 2>&1; then
      command -v "$candidate"
      return 0
    fi
  done
  return 1
}

# ensure_venv FOLDER VERSION [EXTRAS]: FOLDER holds an up-to-date install of sph2vdb[EXTRAS]
# (default: test, which includes blender) on Python VERSION.
ensure_venv() {
  local folder=$1 version=$2 extras=${3:-test} override python stamp
  override="PYTHON${version/./}"
  python=${!override:-}
  if [ ! -x "$folder/bin/python" ]; then
    if [ -z "$python" ] && ! python=$(find_python "$version"); then
      echo "sph2vdb needs Python $version (for Blender's bpy wheel): install it with" \
           "'pyenv install $version' or 'uv python install $version', then rerun" >&2
      exit 1
    fi
    "$python" -m venv "$folder"
  fi
  # A stamp per set of extras keeps reruns fast: reinstall only when pyproject.toml changed
  # (an install of test holds blender's too).
  for stamp in "$folder/.installed-$extras" "$folder/.installed-test"; do
    if [ -f "$stamp" ] && [ ! pyproject.toml -nt "$stamp" ]; then
      return 0
    fi
  done
  echo "setting up $folder (Python $version, sph2vdb[$extras]; 1-2 GB, mostly Blender's bpy)" \
       "..." >&2
  # The venv's own pip (24 with Python 3.13, 22.3 or later with 3.11) installs an editable
  # pyproject package: no upgrade from the index first (10 s).  Byte-compiling at install stays:
  # bpy never writes the .pyc of its own scripts, so without it every Blender start compiles them.
  "$folder/bin/python" -m pip install --quiet -e ".[$extras]"
  touch "$folder/.installed-$extras"
}

ensure_venv .venv 3.13 "${VENV_EXTRAS:-test}"
export PATH="$PWD/.venv/bin:$PATH"
