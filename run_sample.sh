#!/usr/bin/env bash
# The main job on the bundled sample: convert, foam, render a preview.  Output goes to out/sample/.
source "$(dirname "$0")/scripts/ensure-venv.sh"
sph2vdb demo samples/dambreak_box -o out/sample "$@"
