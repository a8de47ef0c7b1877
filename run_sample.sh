#!/usr/bin/env bash
# The main job on the bundled sample: convert, foam, render a preview.  Output goes to out/sample/.
# Only what the job uses is installed (Blender's bpy, not the test tools).
VENV_EXTRAS=blender source "$(dirname "$0")/scripts/ensure-venv.sh"
sph2vdb demo samples/dambreak_box -o out/sample "$@"
