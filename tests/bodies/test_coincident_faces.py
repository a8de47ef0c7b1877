"""Faces two boundary meshes share are moved apart, the smaller mesh's outwards."""

from __future__ import annotations

import numpy as np
import pytest

from sph2vdb.bodies.boundary import COINCIDENT_GAP, Mesh, separate_coincident_faces


def _flume():
    """An open-topped flume 1.9 x 0.22 x 0.36 m: floor, two side walls, two end walls."""
    v = np.array([(x, y, z) for x in (-0.11, 1.79) for y in (0.01, 0.23) for z in (0.01, 0.37)])
    # vertex index = 4 x + 2 y + z (each 0 or 1)
    faces = [[0, 2, 6, 4], [0, 4, 5, 1], [2, 3, 7, 6], [0, 1, 3, 2], [4, 6, 7, 5]]
    return Mesh("boundary_mk10", v, faces, 10)


def _beach():
    """GenCase's beach of the wave case: a prism whose sides lie in the flume's side walls."""
    v = np.array(
        [
            (1.11, 0.01, 0.01),
            (1.11, 0.23, 0.01),
            (1.81, 0.01, 0.01),
            (1.81, 0.01, 0.31),
            (1.81, 0.23, 0.01),
            (1.81, 0.23, 0.31),
        ]
    )
    faces = [[0, 3, 2], [4, 5, 1], [0, 2, 4, 1], [2, 3, 5, 4], [3, 0, 1, 5]]
    return Mesh("boundary_mk11", v, faces, 11)


def test_beach_sides_move_just_outside_the_flume_walls():
    flume, beach = _flume(), _beach()
    moved_flume, moved_beach = separate_coincident_faces([flume, beach])
    np.testing.assert_array_equal(moved_flume.vertices, flume.vertices)  # the larger stays
    gap = COINCIDENT_GAP * np.linalg.norm(flume.vertices.max(0) - flume.vertices.min(0))
    shift = moved_beach.vertices - beach.vertices
    # the side at y = 0.01 goes to y < 0.01, the one at y = 0.23 to y > 0.23 (outside the
    # flume), the bottom below the floor; nothing moves along x
    expected_y = np.where(np.isclose(beach.vertices[:, 1], 0.01), -gap, gap)
    np.testing.assert_allclose(shift[:, 1], expected_y, rtol=1e-9)
    on_floor = np.isclose(beach.vertices[:, 2], 0.01)
    np.testing.assert_allclose(shift[:, 2], np.where(on_floor, -gap, 0.0), rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(shift[:, 0], 0.0)
    assert 1e-6 < gap < 1e-3
    assert moved_beach.faces == beach.faces and moved_beach.mk == 11


def test_faces_in_one_plane_without_common_area_stay():
    flume = _flume()
    beach = _beach()
    # the same prism standing beside the flume: its sides still lie in the walls' planes
    # (y = 0.01, 0.23) and its bottom in the floor's, but no area is shared
    apart = Mesh("apart", beach.vertices + [2.0, 0.0, 0.0], beach.faces)
    _, moved = separate_coincident_faces([flume, apart])
    np.testing.assert_array_equal(moved.vertices, apart.vertices)


def test_a_mesh_alone_is_unchanged():
    (only,) = separate_coincident_faces([_beach()])
    np.testing.assert_array_equal(only.vertices, _beach().vertices)


@pytest.mark.parametrize("order", [(0, 1), (1, 0)])
def test_the_order_of_the_meshes_does_not_matter(order):
    meshes = [_flume(), _beach()]
    moved = separate_coincident_faces([meshes[i] for i in order])
    by_name = {m.name: m for m in moved}
    assert np.abs(by_name["boundary_mk11"].vertices - _beach().vertices).max() > 0
    np.testing.assert_array_equal(by_name["boundary_mk10"].vertices, _flume().vertices)
