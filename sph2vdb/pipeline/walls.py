"""The tank a sequence's water meets, decided once from its case and its first frame.

DualSPHysics' GenCase writes each shape's outline (``<Case>_<Shape>_Dp.vtk``) on the
solid's face, half a ``dp`` off the boundary particles: the face that
``boundary.obj`` draws (:func:`sph2vdb.bodies.boundary_meshes`).  Every fixed,
convex outline becomes a :class:`~sph2vdb.splat.walls.ConvexWall`: a *container*
when most of the first frame's fluid is inside it (the tank), an *obstacle* when
the fluid is outside (a beach, a building standing on the floor).  Bodies that
move are left out: their outline is only where they started.
"""

from __future__ import annotations

from pathlib import Path

from ..frame import ParticleFrame
from ..splat.walls import ConvexWall, convex_wall, inside_share


def tank_walls(
    first: ParticleFrame, mode: str = "auto"
) -> tuple[tuple[ConvexWall, ...], str | None]:
    """The walls of the first frame's case and one line saying what they are.

    Parameters
    ----------
    first : ParticleFrame
        The sequence's first frame: its ``case_xml`` names the case, its fluid
        tells a tank from an obstacle.
    mode : {"auto", "off"}
        ``"off"``: no walls.

    Returns
    -------
    walls : tuple of ConvexWall
        Empty when there is no case, no outline or the mode is off.
    note : str or None
        For the summary: the walls found, or why a case has none; None for data
        without a DualSPHysics case (nothing to say).
    """
    from ..bodies import boundary_meshes
    from ..io.dualsphysics_case import find_case_xml, read_case

    if mode == "off":
        return (), "walls: off"
    case_xml = first.meta.get("case_xml")
    if not case_xml and first.source:  # a PartVTK file: its case is beside it or above
        case_xml = find_case_xml(first.source)
    if not case_xml or not Path(case_xml).is_file():
        return (), None
    blocks = read_case(case_xml).get("mk_blocks", [])
    moving = [b["mk"] for b in blocks if b["type"] != "fixed"]
    meshes, source = boundary_meshes(case_xml=case_xml, exclude_mk=moving)
    if source != "outlines":
        return (), f"walls: none (no GenCase outlines listed in {Path(case_xml).name})"
    fluid = first.positions
    found, skipped = [], []
    for mesh in meshes:
        wall = convex_wall(mesh.vertices, mesh.faces, container=True, name=mesh.name)
        if wall is not None and inside_share(wall, fluid) < 0.5:
            wall = convex_wall(mesh.vertices, mesh.faces, container=False, name=mesh.name)
        if wall is None:
            skipped.append(mesh.name)
        else:
            found.append(wall)
    parts = [f"{w.name} ({'tank' if w.container else 'obstacle'})" for w in found]
    note = "walls: " + (", ".join(parts) or "none")
    if skipped:
        note += f"; not convex solids, so left as they are: {', '.join(skipped)}"
    return tuple(found), note
