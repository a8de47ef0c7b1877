#!/usr/bin/env bash
# Build the foam simulator of VisualSPHysics (García-Feal, Crespo, Gómez-Gesteira 2020), the C++/OpenMP
# tool the project's paper describes, so that benchmarks/bench_foam.py can time it beside sph2vdb.
#
# Usage: benchmarks/build_visualsphysics.sh
#   VISUALSPHYSICS_SRC   a clone (or git directory) of EPhysLab-UVigo/VisualSPHysics; without it the
#                        script clones it from GitHub
#   SPH2VDB_PEER_CACHE   where the build goes (default ${XDG_CACHE_HOME:-~/.cache}/sph2vdb/visualsphysics);
#                        nothing is written into the repository
#
# Needs (Debian 12): cmake, g++, python3-dev and libvtk9-dev (VTK 9.1; its legacy VTK reader is what the
# tool reads DualSPHysics' PartVTK files with):
#   apt-get install --no-install-recommends cmake g++ python3-dev libvtk9-dev
# The tool is a Python extension module (`diffuseparticles.run`) built against the system's python3
# (PYTHON, default /usr/bin/python3, must be the one whose headers CMake's FindPythonLibs finds);
# bench_foam.py runs it in a python3 child process.
set -euo pipefail

COMMIT=6f490f62ae652508d215f8e70b137897de878884 # master of 2023-10-03, the newest commit
CACHE=${SPH2VDB_PEER_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/sph2vdb/visualsphysics}
SRC_URL=${VISUALSPHYSICS_SRC:-https://github.com/EPhysLab-UVigo/VisualSPHysics.git}
PYTHON=${PYTHON:-/usr/bin/python3} # the interpreter whose headers and libpython CMake finds

for tool in cmake g++ "$PYTHON" git; do
    command -v "$tool" >/dev/null || { echo "build_visualsphysics: $tool is missing" >&2; exit 1; }
done
if [ ! -d /usr/lib/x86_64-linux-gnu/cmake/vtk-9.1 ] && ! ls -d /usr/lib/*/cmake/vtk-9* >/dev/null 2>&1; then
    echo "build_visualsphysics: VTK 9 development files are missing (apt-get install libvtk9-dev)" >&2
    exit 1
fi
"$PYTHON" -c "import sysconfig, os, sys; sys.exit(not os.path.exists(sysconfig.get_paths()['include'] + '/Python.h'))" ||
    { echo "build_visualsphysics: Python.h is missing (apt-get install python3-dev)" >&2; exit 1; }

rm -rf "$CACHE/src" "$CACHE/build"
mkdir -p "$CACHE"
git clone -q "$SRC_URL" "$CACHE/src"
git -C "$CACHE/src" checkout -q "$COMMIT"

# The one change: a line on stderr when the VTK reader has parsed the file, so that the benchmark can
# tell reading from binning the particles into buckets (the tool prints its other stages itself).
# Nothing else in its behaviour changes.
FLUID="$CACHE/src/foamsimulator/FluidData.cpp"
sed -i 's|^\(\s*\)reader->Update();|&\n\1std::cerr << "[read done]" << std::endl;|' "$FLUID"
grep -q '\[read done\]' "$FLUID" || { echo "build_visualsphysics: could not mark the read in $FLUID" >&2; exit 1; }

# The project's own CMakeLists and compiler flags (-Ofast -fopenmp -fopenmp-simd with GCC); no build
# type, so that CMake adds no -O level after -Ofast.
cmake -S "$CACHE/src/foamsimulator" -B "$CACHE/build" >"$CACHE/cmake.log" 2>&1 ||
    { tail -20 "$CACHE/cmake.log" >&2; exit 1; }
nice make -C "$CACHE/build" -j2 VERBOSE=1 >"$CACHE/make.log" 2>&1 || { tail -20 "$CACHE/make.log" >&2; exit 1; }

# Its top-level CMakeLists drops the "lib" prefix so that Python can import the module by name.
cp "$CACHE/build/libdiffuseparticles.so" "$CACHE/diffuseparticles.so"
{
    echo "commit $COMMIT"
    echo "python $PYTHON $("$PYTHON" -c 'import platform; print(platform.python_version())')"
    echo "compiler $(g++ --version | head -1)"
    echo "flags $(grep -m1 -o -- '-fopenmp -Ofast.*-fPIC' "$CACHE/make.log")"
    echo "patch FluidData.cpp: one stderr line '[read done]' after the VTK reader's Update()"
} >"$CACHE/BUILD_INFO"
cat "$CACHE/BUILD_INFO"
echo "built $CACHE/diffuseparticles.so"
