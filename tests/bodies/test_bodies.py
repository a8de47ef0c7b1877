"""Rigid bodies: the Kabsch fit, bodies.json, the static boundary, and binding in Blender.

The real-data tests use DualSPHysics' dam break with a floating box (Mk 60):
its native Part_*.bi4 outputs, the PartVTK export of the box and the solver's
own record of the box's centre (PartFloatInfo.ibi4).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

import sph2vdb
from sph2vdb import bodies
from sph2vdb.errors import InputError
from sph2vdb.frame import ParticleFrame

BOX_MK = 60


# --------------------------------------------------------------------------- helpers


def random_rotation(rng) -> np.ndarray:
    """A uniformly random proper rotation (QR of a Gaussian matrix, signs fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def axis_rotation(axis, angle) -> np.ndarray:
    """Rodrigues' rotation about a unit axis."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def synthetic_frames(rest, rotations, translations, rng, *, mk=7, noise=0.0, exact=False):
    """ParticleFrames of ``rest`` moved rigidly, rows shuffled per frame (as the solver does).

    With ``exact`` the positions stay float64 (ParticleFrame stores float32), so a
    test can check the fit itself rather than float32 storage.
    """
    ids = np.arange(100, 100 + len(rest), dtype=np.uint32)
    frames = []
    for r, t in zip(rotations, translations, strict=True):
        moved = rest @ r.T + t + (rng.normal(scale=noise, size=rest.shape) if noise else 0.0)
        order = rng.permutation(len(rest))
        frame = ParticleFrame(
            positions=moved[order],
            arrays={"Idp": ids[order], "Mk": np.full(len(rest), mk, np.uint16)},
        )
        if exact:
            frame.positions = moved[order]
        frames.append(frame)
    return frames


@pytest.fixture(scope="module")
def box_case(shared_data) -> Path:
    return shared_data / "dualsphysics" / "dambreak_box_v54"


@pytest.fixture(scope="module")
def box_frames(box_case):
    files = sorted((box_case / "data").glob("Part_0*.bi4"))
    assert len(files) == 31
    return [sph2vdb.read_particles(f, particles="floating") for f in files]


@pytest.fixture(scope="module")
def box_track(box_frames):
    (track,) = bodies.fit_bodies(box_frames)
    return track


def sorted_positions(frame) -> np.ndarray:
    return frame.positions[np.argsort(frame.arrays["Idp"])].astype(np.float64)


# --------------------------------------------------------------------------- the fit


def test_synthetic_rigid_motion_recovered_within_1e6():
    rng = np.random.default_rng(1)
    rest = rng.uniform(-0.5, 0.5, size=(200, 3)) + [3.0, -1.0, 0.5]
    rotations = [np.eye(3)] + [random_rotation(rng) for _ in range(11)]
    translations = [np.zeros(3)] + [rng.normal(size=3) for _ in range(11)]
    frames = synthetic_frames(rest, rotations, translations, rng, exact=True)
    (track,) = bodies.fit_bodies(frames)
    assert track.mk == 7 and track.count == 200 and len(track) == 12
    np.testing.assert_allclose(track.rest_positions, rest, atol=0)  # ids 100.. in rest order
    for i, (r, t) in enumerate(zip(rotations, translations, strict=True)):
        np.testing.assert_allclose(track.rotations[i], r, atol=1e-6)
        np.testing.assert_allclose(track.translations[i], t, atol=1e-6)
        assert np.abs(track.transform(rest, i) - (rest @ r.T + t)).max() < 1e-6
        assert track.rms[i] < 1e-6
        assert np.linalg.det(track.rotations[i]) == pytest.approx(1.0, abs=1e-12)


def test_float32_frames_shuffled_and_recovered():
    rng = np.random.default_rng(2)
    rest = rng.uniform(0, 0.2, size=(150, 3)) + [1.2, 0.4, 0.05]
    rotations = [np.eye(3)] + [random_rotation(rng) for _ in range(5)]
    translations = [np.zeros(3)] + [rng.normal(scale=0.3, size=3) for _ in range(5)]
    (track,) = bodies.fit_bodies(synthetic_frames(rest, rotations, translations, rng))
    for i, r in enumerate(rotations):
        # float32 storage of metre-sized coordinates limits this to ~1e-7 m.
        np.testing.assert_allclose(track.rotations[i], r, atol=5e-6)
        assert track.max_error[i] < 1e-6


def test_noise_robustness():
    rng = np.random.default_rng(3)
    sigma = 1e-3
    rest = rng.uniform(-0.05, 0.05, size=(500, 3))
    rotations = [np.eye(3), axis_rotation([1, 2, 3], 0.7)]
    translations = [np.zeros(3), np.array([0.1, -0.2, 0.3])]
    frames = synthetic_frames(rest, rotations, translations, rng, noise=sigma)
    (track,) = bodies.fit_bodies(frames)
    relative = track.rotations[1] @ track.rotations[0].T
    angle_error = math.acos(np.clip((np.trace(relative.T @ rotations[1]) - 1) / 2, -1, 1))
    assert angle_error < 5e-3  # radians: ~sigma / body size, far from a wrong answer
    assert np.linalg.norm(track.centres()[1] - (translations[1])) < 5 * sigma
    # Residual of a good fit matches the noise of the two frames together: sqrt(2 * 3) sigma.
    assert track.rms[1] == pytest.approx(math.sqrt(6) * sigma, rel=0.1)


def test_reflection_guard():
    rng = np.random.default_rng(4)
    rest = rng.normal(size=(40, 3)) * [1.0, 0.5, 0.2]
    mirrored = rest * [-1.0, 1.0, 1.0]
    rotation, _, rms = bodies.fit_rigid(rest, mirrored)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    assert rms > 0.05  # a mirror image cannot be matched by a rotation
    # Nearly planar sets are where an unguarded Kabsch returns a reflection.
    flat = rng.normal(size=(30, 3)) * [1.0, 1.0, 1e-9]
    r_true = axis_rotation([0, 1, 1], 2.0)
    rotation, translation, rms = bodies.fit_rigid(flat, flat @ r_true.T + 1.0)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(rotation, r_true, atol=1e-6)
    assert rms < 1e-8


def test_fit_rigid_rejects_mismatched_sets():
    with pytest.raises(ValueError):
        bodies.fit_rigid(np.zeros((3, 3)), np.zeros((4, 3)))


def test_bodies_keyed_by_mk_and_selected():
    rng = np.random.default_rng(5)
    a = rng.uniform(size=(20, 3))
    b = rng.uniform(size=(30, 3)) + 5
    frames = []
    for k in range(3):
        r = axis_rotation([0, 0, 1], 0.3 * k)
        pos = np.vstack([a @ r.T, b + [0.1 * k, 0, 0]])
        ids = np.arange(50, dtype=np.uint32)
        mk = np.array([61] * 20 + [62] * 30, dtype=np.uint16)
        frames.append(ParticleFrame(positions=pos, arrays={"Idp": ids, "Mk": mk}))
    tracks = bodies.fit_bodies(frames, numbers=[10, 11, 12], times=[0.0, 0.5, 1.0])
    assert [t.mk for t in tracks] == [61, 62] and [t.count for t in tracks] == [20, 30]
    assert list(tracks[0].numbers) == [10, 11, 12] and tracks[1].times[2] == 1.0
    np.testing.assert_allclose(tracks[1].translations[2], [0.2, 0, 0], atol=1e-6)
    (only,) = bodies.fit_bodies(frames, mk=62)
    assert only.mk == 62
    with pytest.raises(InputError, match="Mk 99"):
        bodies.fit_bodies(frames, mk=99)


def test_missing_idp_and_lost_particles_are_errors():
    frame = ParticleFrame(positions=np.zeros((4, 3)), arrays={"Mk": np.zeros(4, np.uint16)})
    with pytest.raises(InputError, match="Idp"):
        bodies.fit_bodies([frame])
    full = ParticleFrame(
        positions=np.eye(3).tolist() + [[1, 1, 1]],
        arrays={"Idp": np.arange(4, dtype=np.uint32), "Mk": np.zeros(4, np.uint16)},
    )
    cut = full.select(np.array([True, True, False, False]))
    with pytest.raises(InputError, match="too few"):
        bodies.fit_bodies([full, cut])
    # A particle that disappears (left the domain) does not stop the fit.
    (track,) = bodies.fit_bodies([full, full.select(np.array([True, True, True, False]))])
    assert track.rms[1] < 1e-7


def test_quaternions_are_continuous_through_full_turns():
    angles = np.radians(np.arange(0, 725, 25))
    rotations = [axis_rotation([0.3, -0.2, 1.0], a) for a in angles]
    raw = np.array([bodies.rotation_to_quaternion(r) for r in rotations])
    assert (np.einsum("ij,ij->i", raw[1:], raw[:-1]) < 0).any()  # w >= 0 alone does flip
    q = bodies.continuous_quaternions(raw)
    assert (np.einsum("ij,ij->i", q[1:], q[:-1]) > 0).all()
    for quaternion, rotation in zip(q, rotations, strict=True):
        w, x, y, z = quaternion
        rebuilt = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(rebuilt, rotation, atol=1e-12)


# --------------------------------------------------------------------------- bodies.json


def test_bodies_json_round_trip(tmp_path):
    rng = np.random.default_rng(6)
    rest = rng.uniform(size=(25, 3))
    rotations = [np.eye(3), axis_rotation([1, 0, 0], 1.0), axis_rotation([0, 1, 0], 3.0)]
    translations = [np.zeros(3), np.ones(3), np.array([0.0, 2.0, 0.0])]
    tracks = bodies.fit_bodies(
        synthetic_frames(rest, rotations, translations, rng),
        numbers=[4, 5, 6],
        times=[0.4, None, 0.6],
    )
    path = bodies.write_bodies_json(tmp_path, tracks)
    assert path == os.path.join(tmp_path, "bodies.json")
    assert sorted(os.listdir(tmp_path)) == ["bodies.json"]  # no temporary left behind
    document = json.loads(Path(path).read_text())
    assert document["format"] == "sph2vdb-bodies" and document["version"] == 1
    frame = document["bodies"][0]["frames"][1]
    assert frame["time"] is None and len(frame["rotation"]) == 3 and len(frame["quaternion"]) == 4
    (back,) = bodies.read_bodies_json(path)
    (track,) = tracks
    assert back.mk == track.mk and back.name == track.name and back.count == 25
    np.testing.assert_array_equal(back.numbers, [4, 5, 6])
    assert math.isnan(back.times[1]) and back.times[2] == 0.6
    np.testing.assert_allclose(back.rotations, track.rotations, atol=0)
    np.testing.assert_allclose(back.translations, track.translations, atol=0)
    np.testing.assert_allclose(back.centroid, track.centroid, atol=0)
    np.testing.assert_allclose(back.bounds_max, track.bounds_max, atol=0)


def test_read_bodies_json_errors(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        bodies.read_bodies_json(tmp_path / "bodies.json")
    (tmp_path / "bodies.json").write_text("{not json")
    with pytest.raises(InputError, match="cannot be read"):
        bodies.read_bodies_json(tmp_path)
    (tmp_path / "bodies.json").write_text('{"format": "other"}')
    with pytest.raises(InputError, match="not a sph2vdb-bodies"):
        bodies.read_bodies_json(tmp_path)


# --------------------------------------------------------------------------- static boundary


def _edges_shared_twice(mesh) -> bool:
    counts = {}
    for face in mesh.faces:
        for a, b in zip(face, face[1:] + face[:1], strict=True):
            key = (min(a, b), max(a, b))
            counts[key] = counts.get(key, 0) + 1
    return set(counts.values()) == {2}


def _signed_volume(mesh) -> float:
    v = mesh.vertices
    total = 0.0
    for face in mesh.faces:
        for k in range(1, len(face) - 1):
            total += np.dot(v[face[0]], np.cross(v[face[k]], v[face[k + 1]])) / 6.0
    return total


def test_voxel_surface_of_a_particle_block_is_closed_and_exact():
    dp = 0.02
    grid = np.stack(np.meshgrid(*[np.arange(3) * dp] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    mesh = bodies.voxel_surface(grid + [0.5, 0.2, 0.1], dp)
    assert len(mesh.faces) == 6 * 9
    assert _edges_shared_twice(mesh)
    assert _signed_volume(mesh) == pytest.approx((3 * dp) ** 3, rel=1e-9)  # normals point out
    np.testing.assert_allclose(mesh.vertices.min(axis=0), [0.5 - dp / 2, 0.2 - dp / 2, 0.09])
    np.testing.assert_allclose(mesh.vertices.max(axis=0), [0.55, 0.25, 0.15])


def test_boundary_points_keep_fixed_particles(box_case):
    frame = sph2vdb.read_particles(box_case / "data" / "Part_0000.bi4", particles="all")
    points = bodies.boundary_points(frame)
    assert len(points) == 7846  # the case's fixed count (tank + building)
    assert len(bodies.boundary_points(frame, mk=20)) == 184


def test_boundary_from_gencase_outlines(box_case):
    meshes, source = bodies.boundary_meshes(
        case_xml=box_case / "DamBreakBox.xml", exclude_mk=[BOX_MK]
    )
    assert source == "outlines"
    assert [m.mk for m in meshes] == [10, 11, 20]
    tank = meshes[0]
    assert len(tank.faces) == 5  # an open-topped box
    fixed = sph2vdb.read_particles(box_case / "data" / "Part_0000.bi4", particles="fixed")
    tank_particles = bodies.boundary_points(fixed, mk=10)
    np.testing.assert_allclose(tank.vertices.min(axis=0), tank_particles.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(tank.vertices.max(axis=0), tank_particles.max(axis=0), atol=1e-6)


def test_boundary_from_particles_without_outlines(shared_data, tmp_path):
    frame = sph2vdb.read_particles(
        shared_data / "dualsphysics" / "dambreak_v54" / "data" / "Part_0000.bi4",
        particles="fixed",
    )
    meshes, source = bodies.boundary_meshes(frame, case_xml=tmp_path / "none.xml")
    assert source == "particles" and meshes
    points = bodies.boundary_points(frame)
    lo = np.min([m.vertices.min(axis=0) for m in meshes], axis=0)
    hi = np.max([m.vertices.max(axis=0) for m in meshes], axis=0)
    np.testing.assert_allclose(lo, points.min(axis=0) - 0.01, atol=1e-6)  # dp / 2 outside
    np.testing.assert_allclose(hi, points.max(axis=0) + 0.01, atol=1e-6)
    assert all(_edges_shared_twice(m) for m in meshes)
    path = bodies.write_obj(tmp_path / "boundary.obj", meshes)
    text = Path(path).read_text()
    assert text.count("\no ") == len(meshes)
    assert text.count("\nf ") == sum(len(m.faces) for m in meshes)


# --------------------------------------------------------------------------- the real box


def test_real_box_is_fitted_within_its_own_rigidity(box_frames, box_track):
    track = box_track
    assert track.mk == BOX_MK and track.kind == "floating" and track.count == 252
    assert track.dp == pytest.approx(0.02)
    # DualSPHysics moves floating particles with a first-order update (v + w x r) dt,
    # which stretches the body slightly as it turns; a rigid fit cannot beat that.
    deformation = []
    rest = track.rest_positions
    d0 = np.linalg.norm(rest[:, None] - rest[None], axis=-1)
    for i, frame in enumerate(box_frames):
        now = sorted_positions(frame)
        np.testing.assert_array_equal(np.sort(frame.arrays["Idp"]), track.ids)
        error = np.linalg.norm(track.transform(rest, i) - now, axis=1)
        assert error.max() == pytest.approx(track.max_error[i], abs=1e-9)
        d1 = np.linalg.norm(now[:, None] - now[None], axis=-1)
        deformation.append(np.abs(d1 - d0).max())
    deformation = np.array(deformation)
    assert (track.rms < 1e-4).all()  # observed at most 7.1e-5 m (the last frame)
    assert (track.max_error < 1.5e-4).all()  # observed at most 1.24e-4 m
    assert (track.max_error <= deformation + 1e-6).all()
    still = track.times < 0.44
    assert (track.max_error[still] < 1e-6).all()


def test_real_box_centre_agrees_with_partfloatinfo(box_case, box_track):
    from sph2vdb.io.bi4 import read_float_info

    info = read_float_info(box_case / "data" / "PartFloatInfo.ibi4")
    body = list(info["mk"]).index(BOX_MK)
    np.testing.assert_allclose(info["time"], box_track.times, atol=1e-9)
    gap = np.linalg.norm(box_track.centres() - info["center"][:, body, :], axis=1)
    assert gap.max() < 1e-6  # observed 1.1e-8 m: float32 positions against the solver's doubles


def test_real_box_is_picked_up_around_0_6_to_0_8_s(box_track):
    centres = box_track.centres()
    moved = np.linalg.norm(centres - centres[0], axis=1)
    t = box_track.times
    assert moved[t < 0.44].max() < 1e-3
    at = {round(float(x), 2): i for i, x in enumerate(t)}
    i06, i08 = at[0.6], at[0.8]
    assert moved[i06] > 0.05 and moved[i08] - moved[i06] > 0.1
    assert centres[i08, 2] - centres[0, 2] > 0.01  # lifted
    turned = np.degrees(2 * np.arccos(np.clip(box_track.quaternions()[:, 0], -1, 1)))
    assert turned[i06] > 30 and turned[i08] > 80


def test_bodies_from_sequence_on_bi4_and_vtk(box_case, box_track, tmp_path):
    result = bodies.bodies_from_sequence(box_case / "data", tmp_path / "a")
    assert result["bodies"] == os.path.join(tmp_path, "a", "bodies.json")
    assert result["boundary_source"] == "outlines"
    (track,) = bodies.read_bodies_json(result["bodies"])
    np.testing.assert_allclose(track.rotations, box_track.rotations, atol=1e-12)
    document = json.loads(Path(result["bodies"]).read_text())
    assert document["boundary"]["objects"] == ["boundary_mk10", "boundary_mk11", "boundary_mk20"]
    assert (tmp_path / "a" / "boundary.obj").is_file()

    vtk = bodies.bodies_from_sequence(
        str(box_case / "particles" / "PartFloating_*.vtk"), tmp_path / "b", frames="0:31:5"
    )
    (from_vtk,) = vtk["tracks"]
    assert list(from_vtk.numbers) == [0, 5, 10, 15, 20, 25, 30]
    np.testing.assert_allclose(from_vtk.times, from_vtk.numbers * 0.04, atol=1e-9)  # TimeOut
    np.testing.assert_allclose(from_vtk.rotations, box_track.rotations[::5], atol=1e-9)


def test_bodies_from_sequence_without_bodies(shared_data, tmp_path):
    result = bodies.bodies_from_sequence(
        shared_data / "dualsphysics" / "dambreak_v54" / "data", tmp_path, frames="0:3"
    )
    assert result["bodies"] is None and result["tracks"] == []
    assert result["boundary_source"] == "particles"
    assert not (tmp_path / "bodies.json").exists()
    assert (tmp_path / "boundary.obj").is_file()


# --------------------------------------------------------------------------- Blender


@pytest.fixture()
def blender():
    """A clean, empty Blender session with the add-on's bodies module."""
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    from blender_addon import bodies as addon_bodies

    return bpy, addon_bodies


def _eval_world(bpy, obj, frame, subframe=0.0):
    bpy.context.scene.frame_set(frame, subframe=subframe)
    return np.array(obj.matrix_world, dtype=np.float64)


def test_blender_proxy_keys_reproduce_the_box(blender, box_frames, box_track, tmp_path):
    bpy, addon = blender
    bodies.write_bodies_json(tmp_path, [box_track])
    scene = bpy.context.scene
    (proxy,) = addon.add_body_proxies(str(tmp_path), scene=scene)
    frames = addon.scene_frames(scene, box_track.numbers)
    assert frames[0] == scene.frame_start
    # The box spans its particles plus half a spacing on each side.
    np.testing.assert_allclose(proxy.dimensions, [0.12, 0.14, 0.12], atol=1e-6)
    assert proxy.data.uv_layers and proxy.active_material.name == "SPH2VDB Wood"
    local = box_track.rest_positions - box_track.centroid  # rest particles in the proxy's frame
    for i, frame in enumerate(box_frames):
        world = _eval_world(bpy, proxy, frames[i])
        placed = local @ world[:3, :3].T + world[:3, 3]
        assert np.abs(placed - box_track.transform(box_track.rest_positions, i)).max() < 1e-4
        error = np.linalg.norm(placed - sorted_positions(frame), axis=1).max()
        assert error < box_track.max_error[i] + 1e-6


def test_blender_binding_is_relative_and_continuous(blender, tmp_path):
    bpy, addon = blender
    # A body spinning two full turns: quaternion signs flip unless made continuous.
    rng = np.random.default_rng(7)
    rest = rng.uniform(-0.1, 0.1, size=(30, 3))
    angles = np.radians(np.arange(0, 740, 20))
    rotations = [axis_rotation([0.2, 0.1, 1.0], a) for a in angles]
    translations = [np.array([0.01 * k, 0.0, 0.0]) for k in range(len(angles))]
    (track,) = bodies.fit_bodies(synthetic_frames(rest, rotations, translations, rng))
    bodies.write_bodies_json(tmp_path, [track])
    document = addon.read_bodies(str(tmp_path))
    body = addon.find_body(document, 7)

    scene = bpy.context.scene
    mesh = bpy.data.meshes.new("user")
    obj = bpy.data.objects.new("user", mesh)
    scene.collection.objects.link(obj)
    obj.location = (0.3, -0.2, 0.5)
    obj.rotation_euler = (0.3, 0.2, 0.1)
    obj.scale = (1.2, 1.0, 0.8)
    scene.frame_set(scene.frame_start)
    rest_world = np.array(obj.matrix_world, dtype=np.float64)
    frames = addon.bind_body(obj, body, scene=scene)
    assert obj.rotation_mode == "QUATERNION" and len(frames) == len(angles)
    for i, frame in enumerate(frames):
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = track.rotations[i], track.translations[i]
        np.testing.assert_allclose(_eval_world(bpy, obj, frame), t @ rest_world, atol=1e-5)
    keys = []
    for frame in frames:
        scene.frame_set(frame)
        keys.append(tuple(obj.rotation_quaternion))
    keys = np.array(keys)
    assert (np.einsum("ij,ij->i", keys[1:], keys[:-1]) > 0).all()
    # Halfway between two keys the object sits halfway along the short arc (10 degrees on).
    r_a = _eval_world(bpy, obj, frames[9])[:3, :3]
    r_mid = _eval_world(bpy, obj, frames[9], subframe=0.5)[:3, :3]
    step = np.linalg.inv(r_a / np.linalg.norm(r_a[:, 0])) @ (r_mid / np.linalg.norm(r_mid[:, 0]))
    step_angle = math.degrees(math.acos(np.clip((np.trace(step) - 1) / 2, -1, 1)))
    assert step_angle == pytest.approx(10.0, abs=0.5)
    # Rebinding keeps the placement (the first key is the rest pose).
    addon.bind_body(obj, body, scene=scene)
    np.testing.assert_allclose(_eval_world(bpy, obj, frames[0]), rest_world, atol=1e-5)


def test_blender_bind_operator_and_boundary_import(blender, box_track, box_case, tmp_path):
    bpy, addon = blender
    bodies.write_bodies_json(tmp_path, [box_track])
    meshes, _ = bodies.boundary_meshes(case_xml=box_case / "DamBreakBox.xml", exclude_mk=[60])
    bodies.write_obj(tmp_path / "boundary.obj", meshes)
    addon.register()
    try:
        scene = bpy.context.scene
        target = bpy.data.objects.new("crate", bpy.data.meshes.new("crate"))
        scene.collection.objects.link(target)
        target.location = box_track.centroid
        result = bpy.ops.sph2vdb.bind_body(
            filepath=str(tmp_path / "bodies.json"), body="floating_mk60", target="crate"
        )
        assert result == {"FINISHED"}
        last = addon.scene_frames(scene, box_track.numbers)[-1]
        world = _eval_world(bpy, target, last)
        np.testing.assert_allclose(world[:3, 3], box_track.centres()[-1], atol=1e-5)
        assert target["sph2vdb_body"] == "floating_mk60"
        assert bpy.ops.sph2vdb.import_boundary(filepath=str(tmp_path)) == {"FINISHED"}
        names = sorted(o.name for o in scene.objects if o.name.startswith("boundary_"))
        assert names == ["boundary_mk10", "boundary_mk11", "boundary_mk20"]
        assert len(scene.objects["boundary_mk10"].data.polygons) == 5
        with pytest.raises(RuntimeError, match="no such file"):
            bpy.ops.sph2vdb.bind_body(filepath=str(tmp_path / "x.json"), target="crate")
    finally:
        addon.unregister()


def test_blender_bodies_follow_the_imported_fluid_sequence(blender, box_frames, tmp_path):
    """With an imported fluid, body keys land on the scene frames that show the same outputs."""
    bpy, addon = blender
    from helpers.blender_fixtures import make_sequence

    from blender_addon.importer import import_simulation

    numbers = list(range(0, 6))
    make_sequence(tmp_path, frames=numbers, diffuse=False)
    (track,) = bodies.fit_bodies(box_frames[:6], numbers=numbers)
    bodies.write_bodies_json(tmp_path, [track])
    scene = bpy.context.scene
    import_simulation(str(tmp_path), frame_offset=10, foam=False, camera=False, scene=scene)
    frames = addon.scene_frames(scene, numbers)
    assert frames == [n + 10 for n in numbers]
    (proxy,) = addon.add_body_proxies(str(tmp_path), scene=scene)
    keys = sorted(
        {
            int(p.co[0])
            for curve in proxy.animation_data.action.layers[0].strips[0].channelbags[0].fcurves
            for p in curve.keyframe_points
        }
    )
    assert keys == frames
