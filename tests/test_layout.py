"""The layout holds: stages import only earlier stages, no cycles, and one contract for the folder.

Stages follow the data: particle file -> frame (``io``) -> grids (``splat``) -> ``.vdb``
(``vdb``) -> foam and bodies -> whole sequences (``pipeline``) -> Blender (``blender``) ->
the command line (``cli``).  The modules at the package root (errors, the frame, the output
folder's contract, cell lists, point boxes) sit under every stage.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE = REPO / "sph2vdb"
CONTRACT = PACKAGE / "output_layout.py"

# The order of the stages; a module may import from its own stage or an earlier one.
STAGES = [
    ("sph2vdb.boxes", "sph2vdb.errors", "sph2vdb.frame", "sph2vdb.neighbours",
     "sph2vdb.output_layout", "sph2vdb.version"),
    ("sph2vdb.io",),
    ("sph2vdb.splat",),
    ("sph2vdb.vdb",),
    ("sph2vdb.foam.settings",),
    ("sph2vdb.foam.search",),
    ("sph2vdb.foam.physics",),
    ("sph2vdb.foam.runtime", "sph2vdb.bodies"),
    ("sph2vdb.foam",),
    ("sph2vdb.pipeline",),
    ("sph2vdb.blender",),
    ("sph2vdb.cli",),
    ("sph2vdb",),
]  # fmt: skip


def _modules() -> dict[str, Path]:
    found = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(REPO).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        found[".".join(parts)] = path
    return found


def _imports(name: str, path: Path, modules) -> set[str]:
    """Every sph2vdb module ``name`` imports, at the top or inside functions."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("sph2vdb"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            if not source.startswith("sph2vdb"):
                continue
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                out.add(sub if sub in modules else source)
    out.discard(name)
    return out


def _stage(name: str) -> int:
    best, rank = -1, None
    for index, prefixes in enumerate(STAGES):
        for prefix in prefixes:
            if (name == prefix or name.startswith(prefix + ".")) and len(prefix) > best:
                best, rank = len(prefix), index
    assert rank is not None, f"{name} belongs to no stage"
    return rank


def test_no_import_runs_back_up_a_stage():
    modules = _modules()
    upward = []
    for name, path in modules.items():
        for target in _imports(name, path, modules):
            if _stage(target) > _stage(name):
                upward.append(f"{name} imports {target}")
    assert not upward, upward


def test_no_import_cycle():
    modules = _modules()
    graph = {name: _imports(name, path, modules) & set(modules) for name, path in modules.items()}
    # A package imports what it offers from its own modules; only module-to-module arrows count.
    graph = {n: {t for t in targets if not n.startswith(t + ".")} for n, targets in graph.items()}
    state: dict[str, int] = {}
    cycles = []

    def visit(node, trail):
        state[node] = 1
        for target in graph[node]:
            if state.get(target) == 1:
                cycles.append(trail[trail.index(target) :] + [target])
            elif target not in state:
                visit(target, trail + [target])
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    assert not cycles, cycles


def test_the_root_holds_only_the_shared_model():
    root = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert root == ["__init__.py", "__main__.py", "boxes.py", "errors.py", "frame.py",
                    "neighbours.py", "output_layout.py", "version.py"]  # fmt: skip


def test_the_contract_is_standard_library_only():
    tree = ast.parse(CONTRACT.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert node.level == 0 and node.module.split(".")[0] in sys.stdlib_module_names, (
                node.module
            )
        elif isinstance(node, ast.Import):
            assert all(a.name.split(".")[0] in sys.stdlib_module_names for a in node.names)


def test_the_addon_never_imports_sph2vdb():
    for path in (REPO / "blender_addon").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            assert not any(n.split(".")[0] == "sph2vdb" for n in names), path


def test_the_addon_reads_the_one_contract_without_the_converter():
    script = (
        "import sys, blender_addon.output_layout as o\n"
        "assert not any(m == 'sph2vdb' or m.startswith('sph2vdb.') for m in sys.modules)\n"
        "print(o.contract_path()); print(o.frame_file(7), o.MANIFEST, o.PROGRESS_TAG)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True,
                          text=True, check=True)  # fmt: skip
    path, names = done.stdout.splitlines()
    assert Path(path) == CONTRACT
    assert names == "fluid_0007.vdb manifest.json [sph2vdb] "


def test_the_zip_packs_the_same_contract(tmp_path):
    from blender_addon import build

    target = build.build(tmp_path)
    with zipfile.ZipFile(target) as archive:
        packed = archive.read("_output_layout.py")
        names = archive.namelist()
    assert packed == CONTRACT.read_bytes()
    assert "output_layout.py" in names  # the loader, which takes the packed copy first


@pytest.mark.parametrize(
    "rule",
    ["fluid_", "manifest.json", "mkstemp", "bodies.json", "[sph2vdb] ", "sph2vdb-bodies"],
)
def test_each_rule_of_the_folder_is_written_once(rule):
    """Outside the contract, code names these only in prose (docstrings, comments, help)."""
    offenders = []
    for path in list(PACKAGE.rglob("*.py")) + list((REPO / "blender_addon").rglob("*.py")):
        if path == CONTRACT:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                text = node.value
                if rule in text and not _is_prose(text):
                    offenders.append(f"{path.relative_to(REPO)}:{node.lineno}: {text!r}")
            elif isinstance(node, ast.Attribute) and node.attr == rule:
                offenders.append(f"{path.relative_to(REPO)}:{node.lineno}")
    assert not offenders, offenders


def _is_prose(text: str) -> bool:
    """A docstring, help text or message (words and spaces), not a name being built."""
    return " " in text.strip() and len(text.split()) > 2


# What Blender's bpy wheel brings besides bpy itself (the add-on runs inside Blender)
_BLENDER_MODULES = {"bpy", "bpy_extras", "mathutils", "openvdb", "_cycles", "bmesh"}


def test_the_code_imports_only_what_the_install_declares():
    """Every third-party import of the package and the add-on is a declared dependency.

    VTK in particular is a test tool only (the reference the own readers are checked
    against): the package reads every VTK file itself, and the install is 565 MB lighter.
    """
    import tomllib

    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    declared = project["dependencies"] + extras["blender"] + extras["dask"]
    allowed = {re.split(r"[<>=;\[ ]", spec, maxsplit=1)[0].strip() for spec in declared}
    allowed = (allowed - {"bpy"}) | _BLENDER_MODULES | {"distributed"}
    imported = {}
    for root in (PACKAGE, REPO / "blender_addon"):
        for path in root.rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and not node.level:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    ours = top in ("sph2vdb", "blender_addon")
                    if not ours and top not in sys.stdlib_module_names:
                        imported.setdefault(top, path.relative_to(REPO))
    undeclared = {name: str(where) for name, where in imported.items() if name not in allowed}
    assert not undeclared
    assert "vtk" not in imported and "vtk" not in allowed
