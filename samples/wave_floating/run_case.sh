#!/usr/bin/env bash
# Rebuild the wave case from its definition with the DualSPHysics tools.
#
#   DSPH_BIN=/path/to/dualsphysics/bin/linux samples/wave_floating/run_case.sh OUT_DIR
#
# DSPH_BIN holds GenCase_linux64 and DualSPHysics5.4CPU_linux64 (and, optionally, PartVTK_linux64).
# Writes OUT_DIR/WaveFloating.xml + GenCase outputs, OUT_DIR/data (native .bi4) and, when
# PartVTK is there, OUT_DIR/particles (PartFluid/PartFloating/PartMoving_%04d.vtk, PartBound_0000.vtk).
# THREADS (default 2) sets the solver's OpenMP threads; NICE (default 10) its niceness.
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
out=${1:?usage: DSPH_BIN=... $0 OUT_DIR}
bin=${DSPH_BIN:?set DSPH_BIN to the folder with GenCase_linux64 and DualSPHysics5.4CPU_linux64}
threads=${THREADS:-2}
nice_level=${NICE:-10}
name=WaveFloating

for tool in GenCase_linux64 DualSPHysics5.4CPU_linux64; do
    [ -x "$bin/$tool" ] || { echo "run_case.sh: $bin/$tool: not found or not executable" >&2; exit 2; }
done
if [ -e "$out/data" ]; then
    echo "run_case.sh: $out/data exists; remove it or choose another OUT_DIR" >&2
    exit 2
fi
mkdir -p "$out"
cp "$here/${name}_Def.xml" "$out/"
export LD_LIBRARY_PATH=${LD_LIBRARY_PATH:-}:$bin
cd "$out"

# GenCase: particles, the case XML and the shapes' outlines (<Case>_<Shape>_Dp.vtk).
"$bin/GenCase_linux64" "${name}_Def" "$name" -save:all

# The solver, CPU, native output in data/; -svres writes Run.out's summary tables.
start=$(date +%s)
nice -n "$nice_level" "$bin/DualSPHysics5.4CPU_linux64" -cpu -ompthreads:"$threads" \
    "$name" . -dirdataout data -svres
echo "run_case.sh: solver wall time $(( $(date +%s) - start )) s"

if [ -x "$bin/PartVTK_linux64" ]; then
    "$bin/PartVTK_linux64" -dirin data -savevtk particles/PartFluid -onlytype:-all,+fluid \
        -vars:+idp,+vel,+rhop,+type
    "$bin/PartVTK_linux64" -dirin data -savevtk particles/PartFloating -onlytype:-all,+floating \
        -vars:+idp,+vel,+type,+mk
    "$bin/PartVTK_linux64" -dirin data -savevtk particles/PartMoving -onlytype:-all,+moving \
        -vars:+idp,+vel,+type,+mk
    "$bin/PartVTK_linux64" -dirin data -first:0 -last:0 -savevtk particles/PartBound \
        -onlytype:-all,+bound -vars:+idp,+type,+mk
fi
