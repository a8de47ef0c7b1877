#!/usr/bin/env bash
# The whole test suite on Blender 5.3 (Python 3.13), then the add-on's tests (marker "blender")
# on Blender 4.5 LTS (Python 3.11).  With arguments: only pytest on 5.3, with those arguments.
source "$(dirname "$0")/scripts/ensure-venv.sh"
status=0
if [ $# -eq 0 ]; then
  echo "--- ruff: lint and formatting ---"
  python -m ruff check . && python -m ruff format --check . || status=$?
fi
python -m pytest "$@" || status=$?
if [ $# -eq 0 ]; then
  ensure_venv .venv-lts 3.11
  echo "--- the add-on on Blender 4.5 LTS ---"
  .venv-lts/bin/python -m pytest -m blender || status=$?
fi
exit $status
