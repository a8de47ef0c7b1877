#!/usr/bin/env bash
# The whole test suite (a few minutes on 2 cores; Numba caches its compiled kernels on disk).
source "$(dirname "$0")/scripts/ensure-venv.sh"
python -m pytest "$@"
