"""Rigid transforms of floating and moving bodies, fitted per frame (Kabsch, matched by Idp)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputError
from ..frame import ParticleFrame

# DualSPHysics' particle type codes, as PartVTK and the bi4 reader write them in ``Type``.
TYPE_FIXED, TYPE_MOVING, TYPE_FLOATING = 0, 1, 2
_KIND_OF_TYPE = {TYPE_MOVING: "moving", TYPE_FLOATING: "floating"}


# --------------------------------------------------------------------------- fitting


def fit_rigid(rest: np.ndarray, current: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares rigid transform from one point set onto another (Kabsch).

    Parameters
    ----------
    rest, current : ndarray, shape (N, 3)
        Corresponding points (row i of one is row i of the other).

    Returns
    -------
    rotation : ndarray, float64, shape (3, 3)
        A proper rotation (determinant +1, never a reflection).
    translation : ndarray, float64, shape (3,)
        So that ``current ≈ rest @ rotation.T + translation``.
    rms : float
        Root-mean-square distance between the transformed ``rest`` and ``current``.

    Notes
    -----
    With fewer than three non-collinear points the rotation about their line is
    undetermined; the one returned is still a proper rotation that fits them.

    Examples
    --------
    >>> import numpy as np
    >>> p = np.random.default_rng(0).normal(size=(10, 3))
    >>> r, t, rms = fit_rigid(p, p + [1.0, 0.0, 0.0])
    >>> np.allclose(r, np.eye(3)), np.allclose(t, [1, 0, 0]), rms < 1e-12
    (True, True, True)
    """
    p = np.asarray(rest, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(current, dtype=np.float64).reshape(-1, 3)
    if len(p) != len(q) or len(p) == 0:
        raise ValueError(f"need two equally long, non-empty point sets, got {len(p)} and {len(q)}")
    cp, cq = p.mean(axis=0), q.mean(axis=0)
    u, _, vt = np.linalg.svd((p - cp).T @ (q - cq))
    # Flip the weakest axis when the best orthogonal fit is a mirror image.
    d = 1.0 if np.linalg.det(vt.T @ u.T) >= 0.0 else -1.0
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    translation = cq - rotation @ cp
    residual = p @ rotation.T + translation - q
    rms = float(np.sqrt(np.mean(np.einsum("ij,ij->i", residual, residual))))
    return rotation, translation, rms


def rotation_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix, with ``w >= 0``.

    Uses the largest of the four diagonal combinations as pivot so it stays
    accurate for rotations near 180 degrees.
    """
    m = np.asarray(rotation, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    candidates = (trace, m[0, 0], m[1, 1], m[2, 2])
    pivot = int(np.argmax(candidates))
    if pivot == 0:
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif pivot == 1:
        s = 2.0 * math.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 0.0))
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif pivot == 2:
        s = 2.0 * math.sqrt(max(1.0 + m[1, 1] - m[0, 0] - m[2, 2], 0.0))
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + m[2, 2] - m[0, 0] - m[1, 1], 0.0))
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    q = np.array(q) / np.linalg.norm(q)
    return -q if q[0] < 0 else q


def continuous_quaternions(quaternions: np.ndarray) -> np.ndarray:
    """Flip signs so consecutive quaternions lie in the same hemisphere.

    ``q`` and ``-q`` are the same rotation, but interpolating between keys of
    opposite sign swings the long way round; choosing each sign against the
    previous key keeps the interpolation on the short arc.
    """
    q = np.array(quaternions, dtype=np.float64).reshape(-1, 4)
    for i in range(1, len(q)):
        if np.dot(q[i - 1], q[i]) < 0.0:
            q[i] = -q[i]
    return q


@dataclass
class BodyTrack:
    """One rigid body's motion over a sequence.

    Frame ``i`` maps a rest position ``p`` to ``rotations[i] @ p + translations[i]``.

    Attributes
    ----------
    mk : int or None
        The body's Mk (as PartVTK writes it); None when the input had no ``Mk``.
    name : str
        ``"floating_mk60"``-style label used for objects in Blender.
    kind : str
        ``"floating"``, ``"moving"`` or ``"body"`` (unknown).
    ids : ndarray of uint32 or None
        The particles' ``Idp``, sorted (None after :func:`read_bodies_json`).
    rest_positions : ndarray (N, 3) or None
        Positions at the first frame, in ``ids`` order (None after reading JSON).
    count : int
        Number of particles in the body.
    centroid : ndarray (3,)
        Mean rest position (the centre of mass for DualSPHysics' equal-mass particles).
    bounds_min, bounds_max : ndarray (3,)
        Axis-aligned bounds of the rest particle centres.
    dp : float or None
        Particle spacing: the body's surface lies about ``dp / 2`` beyond its particle centres.
    numbers, times, rotations, translations, rms, max_error : ndarray
        Per frame: source frame number, time in s (NaN when unknown), (3, 3)
        rotation, (3,) translation, RMS and largest residual of the fit in metres.
    """

    mk: int | None
    name: str
    kind: str
    count: int
    centroid: np.ndarray
    bounds_min: np.ndarray
    bounds_max: np.ndarray
    numbers: np.ndarray
    times: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    rms: np.ndarray
    max_error: np.ndarray
    dp: float | None = None
    ids: np.ndarray | None = None
    rest_positions: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.numbers)

    def frames_from(self, start: int) -> BodyTrack:
        """The track without its first ``start`` frames; the rest pose stays what it was."""
        per_frame = ("numbers", "times", "rotations", "translations", "rms", "max_error")
        return replace(self, **{name: getattr(self, name)[start:] for name in per_frame})

    def transform(self, points: np.ndarray, index: int) -> np.ndarray:
        """Move rest-pose ``points`` (N, 3) to where they are at frame ``index``."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return p @ self.rotations[index].T + self.translations[index]

    def centres(self) -> np.ndarray:
        """The rest centroid carried along the motion: shape (F, 3)."""
        return np.einsum("fij,j->fi", self.rotations, self.centroid) + self.translations

    def quaternions(self) -> np.ndarray:
        """Per-frame rotations as sign-continuous unit quaternions ``(w, x, y, z)``: (F, 4)."""
        return continuous_quaternions([rotation_to_quaternion(r) for r in self.rotations])


def _body_keys(frame: ParticleFrame, mk) -> np.ndarray:
    """Body key of every particle: its Mk, else its Type, else one body for all."""
    if "Mk" in frame.arrays:
        return frame.arrays["Mk"].astype(np.int64)
    if "Type" in frame.arrays:
        return -1 - frame.arrays["Type"].astype(np.int64)  # negative: a type, not an Mk
    if mk is not None:
        raise InputError(frame.source, "has no Mk array to select bodies by Mk")
    return np.full(len(frame), -100, dtype=np.int64)


def _describe_key(key: int, frame: ParticleFrame) -> tuple[int | None, str, str]:
    """(mk, name, kind) for a body key from :func:`_body_keys`."""
    if key >= 0:
        kind = "body"
        if "Type" in frame.arrays:
            types = frame.arrays["Type"][frame.arrays["Mk"] == key]
            kind = _KIND_OF_TYPE.get(int(types[0]), "body") if len(types) else "body"
        for entry in frame.meta.get("floatings", []) or []:
            if entry.get("mk") == key:
                kind = entry.get("type", kind) or kind
        return key, f"{kind}_mk{key}", kind
    if key == -100:
        return None, "body", "body"
    kind = _KIND_OF_TYPE.get(-1 - key, "body")
    return None, kind, kind


def _selected(keys: np.ndarray, mk) -> list[int]:
    found = [int(k) for k in np.unique(keys)]
    if mk is None:
        return found
    wanted = {int(m) for m in (mk if isinstance(mk, Iterable) else [mk])}
    return [k for k in found if k in wanted]


def _spacing(points: np.ndarray, frame: ParticleFrame) -> float | None:
    """The case's dp, else the rest body's median nearest-neighbour distance (a rigid lattice)."""
    dp = frame.meta.get("dp")
    if dp:
        return float(dp)
    if len(points) < 2:
        return None
    # A few sample particles against all of them: O(N) memory, enough for a lattice's spacing.
    nearest = []
    for p in points[:: max(1, len(points) // 64)]:
        d = np.linalg.norm(points - p, axis=1)
        d = d[d > 0]
        if len(d):
            nearest.append(d.min())
    return float(np.median(nearest)) if nearest else None


def fit_bodies(
    frames: Sequence[ParticleFrame],
    mk=None,
    *,
    numbers: Sequence[int] | None = None,
    times: Sequence[float | None] | None = None,
) -> list[BodyTrack]:
    """Fit each rigid body's transform at every frame relative to the first frame.

    Parameters
    ----------
    frames : sequence of ParticleFrame
        The body particles of each frame (e.g. ``read_particles(path,
        particles="floating")``), each with an ``Idp`` array.  Bodies are told
        apart by ``Mk``; without it, by ``Type``; without both the frame is one body.
    mk : int or iterable of int, optional
        Fit only these Mk values.
    numbers : sequence of int, optional
        The frames' source numbers (default 0, 1, 2, ...).
    times : sequence of float, optional
        The frames' times in s (default ``frame.time``).

    Returns
    -------
    list of BodyTrack
        One per body, ordered by Mk.

    Raises
    ------
    InputError
        When a frame lacks ``Idp``, a body loses too many particles to be
        fitted, or ``mk`` selects nothing.
    """
    if not frames:
        raise ValueError("no frames to fit")
    numbers = list(range(len(frames))) if numbers is None else [int(n) for n in numbers]
    if len(numbers) != len(frames):
        raise ValueError(f"{len(numbers)} frame numbers for {len(frames)} frames")
    if times is None:
        times = [f.time for f in frames]
    times = np.array([np.nan if t is None else float(t) for t in times], dtype=np.float64)
    for frame in frames:
        if "Idp" not in frame.arrays:
            raise InputError(frame.source, "has no Idp array: body particles cannot be matched")
    first = frames[0]
    first_keys = _body_keys(first, mk)
    keys = _selected(first_keys, mk)
    if not keys:
        raise InputError(first.source, f"holds no body particles with Mk {mk}")

    tracks = []
    for key in keys:
        rest_mask = first_keys == key
        order = np.argsort(first.arrays["Idp"][rest_mask], kind="stable")
        ids = first.arrays["Idp"][rest_mask][order]
        rest = first.positions[rest_mask][order].astype(np.float64)
        need = min(3, len(ids))
        rotations = np.empty((len(frames), 3, 3))
        translations = np.empty((len(frames), 3))
        rms = np.empty(len(frames))
        worst = np.empty(len(frames))
        for i, frame in enumerate(frames):
            mask = _body_keys(frame, mk) == key
            frame_ids = frame.arrays["Idp"][mask]
            at = np.searchsorted(ids, frame_ids)
            at = np.minimum(at, len(ids) - 1)
            known = ids[at] == frame_ids  # particles created or renumbered later are ignored
            if known.sum() < need:
                raise InputError(
                    frame.source,
                    f"body {key} keeps {int(known.sum())} of {len(ids)} particles: too few to fit",
                )
            p = rest[at[known]]
            q = frame.positions[mask][known].astype(np.float64)
            rotations[i], translations[i], rms[i] = fit_rigid(p, q)
            residual = p @ rotations[i].T + translations[i] - q
            worst[i] = float(np.sqrt(np.einsum("ij,ij->i", residual, residual).max()))
        mk_value, name, kind = _describe_key(key, first)
        tracks.append(
            BodyTrack(
                mk=mk_value,
                name=name,
                kind=kind,
                count=len(ids),
                centroid=rest.mean(axis=0),
                bounds_min=rest.min(axis=0),
                bounds_max=rest.max(axis=0),
                numbers=np.array(numbers, dtype=np.int64),
                times=times.copy(),
                rotations=rotations,
                translations=translations,
                rms=rms,
                max_error=worst,
                dp=_spacing(rest, first),
                ids=ids,
                rest_positions=rest,
            )
        )
    return tracks
