"""Build the installable extension zip of the add-on.

    python -m blender_addon.build -o dist/
    python blender_addon/build.py -o dist/

Writes ``dist/sph2vdb-VERSION.zip`` with ``blender_manifest.toml`` and the add-on's Python
files at the top level, as Blender's "Install from Disk" expects.  Pure Python: no compiled
modules are packed, so one zip works on every platform.  The output folder's contract,
``sph2vdb/output_layout.py``, is copied in as ``_output_layout.py`` (see
``blender_addon/output_layout.py``), so the installed add-on needs no sph2vdb.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
CONTRACT = HERE.parent / "sph2vdb" / "output_layout.py"  # packed as _output_layout.py
REQUIRED = (
    "schema_version",
    "id",
    "version",
    "name",
    "tagline",
    "maintainer",
    "type",
    "blender_version_min",
    "license",
)
# Never packed: build helpers, caches and compiled files.
EXCLUDED_NAMES = {"build.py", "_output_layout.py"}
EXCLUDED_SUFFIXES = {".pyc", ".pyo", ".so", ".pyd", ".dll", ".dylib"}


def read_manifest(folder: Path = HERE) -> dict:
    """Parse ``blender_manifest.toml`` and check the fields Blender requires."""
    path = folder / "blender_manifest.toml"
    with path.open("rb") as handle:
        manifest = tomllib.load(handle)
    missing = [key for key in REQUIRED if key not in manifest]
    if missing:
        raise ValueError(f"{path}: missing {', '.join(missing)}")
    return manifest


def package_files(folder: Path = HERE) -> list[Path]:
    """Files that go into the zip, relative to ``folder``."""
    files = []
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder)
        if path.is_dir() or "__pycache__" in rel.parts or rel.name.startswith("."):
            continue
        if rel.name in EXCLUDED_NAMES or path.suffix in EXCLUDED_SUFFIXES:
            continue
        files.append(rel)
    return files


def build(output: Path, folder: Path = HERE) -> Path:
    """Write the zip into the folder ``output`` and return its path."""
    manifest = read_manifest(folder)
    output.mkdir(parents=True, exist_ok=True)
    target = output / f"{manifest['id']}-{manifest['version']}.zip"
    with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for rel in package_files(folder):
            archive.write(folder / rel, rel.as_posix())
        archive.write(CONTRACT, "_output_layout.py")
    return target


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default="dist", help="folder for the zip")
    args = parser.parse_args(argv)
    try:
        target = build(Path(args.output))
    except (OSError, ValueError) as exc:
        print(f"build failed: {exc}", file=sys.stderr)
        return 1
    print(target)
    return 0


if __name__ == "__main__":
    sys.exit(main())
