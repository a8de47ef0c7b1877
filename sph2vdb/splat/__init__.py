"""Sparse block splatting of SPH particles: level set, fog density, velocity and attribute grids.

Public API
----------
``splat_frame(positions, *, voxel_size, h, volumes, kernel="wendland", velocity=None,
attributes=None, surface="zhu-bridson", half_width=3, smoothing=0, particle_radius=None,
density=True) -> dict[str, SparseGrid]``
    All grids of one frame from one gather pass: ``"surface"`` (level set;
    none when ``surface=None``), ``"density"`` (fog; none when
    ``density=False``), ``"velocity"`` (vector, when ``velocity`` is given) and
    one float grid per entry of ``attributes``, under its own name.
``splat_fog(positions, weights, *, voxel_size, h, kernel="wendland", name="density")
-> SparseGrid``
    One fog grid ``sum_j w_j W(x - x_j, h)`` (foam, spray and bubbles).

Every grid lies on the world lattice where voxel ``(i, j, k)`` is at
``(i, j, k) * voxel_size``, in 8^3 tiles (OpenVDB leaves).  Only tiles near a
particle are stored, so time and memory follow the particles and the surface,
never the bounding box: a stray particle far away adds a handful of tiles.

What the grids hold
-------------------
With weights ``w_j(x) = V_j W(x - x_j, h)`` (``V_j`` the particle volume,
``m / rho`` or ``dp^3``; support ``2 h``):

- ``density``: the colour field ``c = sum_j w_j``, about 1 inside the fluid and
  0 beyond the support (background 0);
- ``velocity`` and attributes: Shepard averages ``sum_j w_j v_j / sum_j w_j``
  wherever ``c > 0`` (the fluid and the band around it), 0 elsewhere;
- ``surface``: a narrow-band signed distance in world units, negative inside,
  with background ``half_width * voxel_size``.  Voxels at or beyond the
  background are stored as ``+background`` (inactive) and the tiles cover the
  whole band, so the writer's ``signedFloodFill`` makes the interior negative.

The level set is built from a raw function whose zero crossing is the surface;
:func:`sph2vdb.splat.levelset.redistance` then makes it a distance (slope 1) across
the band without moving the crossing, and ``smoothing`` passes of
mean-curvature flow (:func:`sph2vdb.splat.levelset.smooth`) can soften particle-scale
bumps.  Each method is calibrated so that a flat face of a cubic particle
lattice lands half a spacing beyond its outermost centres (the boundary of the
continuum the particles sample; ``dp`` is the cube root of the mean volume):

``"zhu-bridson"`` (default)
    ``phi = |x - xbar| - rbar`` with ``xbar`` the kernel-averaged position
    (Zhu & Bridson 2005).  In the bulk ``xbar`` tends to ``x``, so ``phi`` tends
    to ``-rbar``: negative, though no distance until redistanced.  ``rbar`` is
    the mean ``|x - xbar|`` on the continuum boundary of a semi-infinite
    lattice (:func:`flat_face_calibration`; 0.514 dp for Wendland C2 at
    h = dp, 0.525 dp for the cubic spline).  Where particles clump (solver
    output pairs them up), ``xbar`` can stray from ``x`` in the gaps although
    the colour field is full: where ``phi > 0`` but ``c > 1/2`` the
    colour field's estimate ``(1/2 - c) / slope`` (:func:`face_slope`, negative
    there) is used instead, which removed 80-98 % of the bubbles inside the
    DualSPHysics dam break.  Isolated particles stay visible as droplets of
    radius ``rbar``.
``"colour-field"``
    The ``c = 1/2`` iso-surface, which is the continuum boundary by symmetry.
    Needs correct volumes; isolated particles (``c < 1/2``) vanish.
``"spheres"``
    Union of spheres of radius ``particle_radius`` (default ``dp``, which
    leaves no voids between lattice neighbours), moved inwards by the mean
    height of that union above a flat lattice face (0.411 dp for radius dp) as
    an OpenVDB user would with an offset filter.  Bumpy at the particle scale.
``"anisotropic"``
    The colour field of ellipsoidal kernels shaped by each particle's
    neighbourhood (Yu & Turk 2013, :mod:`sph2vdb.splat.anisotropy`), mapped
    through a flat lattice face's profile into a distance and moved out by
    that face's calibrated depth; its own gather
    (:mod:`sph2vdb.splat.ellipsoid_gather`) on the same binning.  Flat on calm
    water without the denoising, about 9 times the cost.

Measured on the project's tests (voxel = dp/2, h = dp): flat faces within
0.03 voxel (0.2 for spheres), a lattice-filled sphere within 0.15 voxel on
average; the three methods cost about the same.  On real solver output whose
particles clump, h = dp leaves small bubbles inside the fluid with every
method; h = 1.25 dp removes them at about 1.9 times the cost.

How it runs
-----------
:mod:`sph2vdb.splat.binning` sorts the particles into tiles and lists the tiles a
frame needs; :func:`sph2vdb.splat.gather.gather` computes every grid's voxels in one
pass; :mod:`sph2vdb.splat.calibration` holds the constants that put a flat lattice
face where it belongs; :mod:`sph2vdb.splat.levelset` redistances and smooths.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import anisotropy, bandfilter, blocks, bubbles, budget, levelset, walls
from .binning import layout, reach_of, take_rows
from .calibration import centre_value, face_slope, flat_face_calibration, flat_face_profile
from .ellipsoid_gather import raw_level_set
from .gather import (
    ANISOTROPIC,
    COLOUR_FIELD,
    NO_SURFACE,
    SPHERES,
    ZHU_BRIDSON,
    Lookup,
    Outputs,
    Particles,
    Splatting,
    gather,
    placeholder_call,
)
from .grids import FOG_VOLUME, LEVEL_SET, TILE, UNKNOWN, SparseGrid
from .kernels import SUPPORT, kernel_id

DENOISE = 3.0  # voxels: the default width of the level set's denoising filter
SURFACES = {
    "spheres": SPHERES,
    "zhu-bridson": ZHU_BRIDSON,
    "colour-field": COLOUR_FIELD,
    "anisotropic": ANISOTROPIC,
}


def _as_positions(positions):
    positions = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3)
    if not np.isfinite(positions).all():
        raise ValueError("positions hold NaN or infinite values; drop those particles first")
    return positions


def _per_particle(values, n, name):
    """A scalar as a 1-element float32 array, or an (N,) array checked and made float32."""
    arr = np.asarray(values, dtype=np.float32)
    if arr.ndim == 0:
        return arr.reshape(1)
    arr = np.ascontiguousarray(arr.reshape(-1))
    if len(arr) != n:
        raise ValueError(f"{name} has {len(arr)} values for {n} particles")
    return arr


def _check_common(voxel_size, h):
    if not voxel_size > 0:
        raise ValueError("voxel_size must be positive")
    if not h > 0:
        raise ValueError("h must be positive")


def splat_fog(
    positions: np.ndarray,
    weights,
    *,
    voxel_size: float,
    h: float,
    kernel: str = "wendland",
    name: str = "density",
) -> SparseGrid:
    """Splat particles into one fog grid ``f(x) = sum_j w_j W(x - x_j, h)``.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Particle centres (world units).
    weights : float or ndarray, shape (N,)
        Per-particle weights; volumes (``m / rho``) give a colour field that is
        about 1 inside a fluid.  ``W`` is in 1 / length^3, so the result has the
        units of ``weights`` / length^3.
    voxel_size : float
        Voxel edge (world units).
    h : float
        Smoothing length; the support is ``2 h``.
    kernel : {"wendland", "cubic"}
        SPH kernel.
    name : str
        Grid name.

    Returns
    -------
    SparseGrid
        Fog volume, background 0; only tiles with a non-zero voxel are stored.

    Examples
    --------
    >>> import numpy as np
    >>> grid = splat_fog(np.zeros((1, 3)), 1e-6, voxel_size=0.01, h=0.02, name="foam")
    >>> grid.name, grid.grid_class, len(grid) > 0
    ('foam', 'fog_volume', True)
    """
    grids = _splat(
        _as_positions(positions),
        weights,
        voxel_size=voxel_size,
        h=h,
        kernel=kernel,
        velocity=None,
        attributes=None,
        surface=None,
        half_width=0,
        smoothing=0,
        particle_radius=None,
        density=True,
    )
    fog = grids["density"]
    fog.name = name
    return fog


def splat_frame(
    positions: np.ndarray,
    *,
    voxel_size: float,
    h: float,
    volumes,
    kernel: str = "wendland",
    velocity: np.ndarray | None = None,
    attributes: dict[str, np.ndarray] | None = None,
    surface: str | None = "zhu-bridson",
    half_width: int = 3,
    smoothing: int = 0,
    particle_radius: float | None = None,
    density: bool = True,
    velocity_voxel_size: float | None = None,
    denoise: float = DENOISE,
    fill_bubbles: float = 0.0,
    max_memory: int | None = None,
    block_tiles: int | tuple[int, int, int] | None = None,
    scratch: str | None = None,
    tank: tuple[walls.ConvexWall, ...] = (),
) -> dict[str, SparseGrid]:
    """Splat one particle frame into surface, density, velocity and attribute grids.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Finite particle centres (world units).
    voxel_size : float
        Voxel edge; half the particle spacing ``dp`` resolves the surface well.
    h : float
        Splatting smoothing length (support ``2 h``).  This is a rendering
        choice, not the solver's ``h``: ``h = dp`` keeps the density ripple of a
        particle lattice under 4 % (Wendland) and the footprint at 4 voxels when
        ``voxel_size = dp / 2``; 1.25 dp smooths the clumps of real solver
        output (no bubbles inside the fluid).  Cost grows as ``(h / voxel_size)^3``.
    volumes : float or ndarray, shape (N,)
        Particle volumes ``m / rho`` (or ``dp^3`` when mass or density are
        missing).
    kernel : {"wendland", "cubic"}
        SPH kernel; both have support ``2 h``.
    velocity : ndarray, shape (N, 3), optional
        Particle velocities; gives a ``velocity`` grid (Shepard average).
    attributes : dict of str to ndarray, optional
        Named per-particle scalars (``Press`` ...), each giving a float grid of
        its Shepard average under the same name.
    surface : {"zhu-bridson", "colour-field", "spheres", "anisotropic"} or None
        Level-set method (see the module docstring); None skips the surface.
    half_width : int
        Narrow-band half width in voxels; the level set's background is
        ``half_width * voxel_size``.
    smoothing : int
        Passes of mean-curvature smoothing of the level set.
    denoise : float
        Width (Gaussian sigma, in voxels, at most 4) of the level set's
        denoising filter (:func:`sph2vdb.bandfilter.denoise`: a still pool's
        particle-scale ripple goes, planes stay where they are, no value of the
        level set changes by more than half a voxel); 0 turns it off.
    fill_bubbles : float
        Volume (world units cubed) up to which an air pocket enclosed by water
        (:mod:`sph2vdb.splat.bubbles`) is filled before the redistancing; 0
        keeps every pocket.  In blocks, a pocket that crosses a block's halo
        (a few tiles) is kept.
    particle_radius : float, optional
        ``"spheres"``: the sphere radius (default ``dp``; it must be below
        ``2 h``).  ``"zhu-bridson"``: the radius ``rbar`` (default from
        :func:`flat_face_calibration`).  Ignored by ``"colour-field"``.
    density : bool
        Also return the ``density`` fog grid.
    velocity_voxel_size : float, optional
        Voxel edge of the ``velocity`` grid (default ``voxel_size``), on its own
        world-anchored lattice: voxel ``(i, j, k)`` at ``(i, j, k) *
        velocity_voxel_size``.  At 2, 4 or 8 times ``voxel_size`` it is the
        Shepard average at every 2nd (4th, 8th) voxel of the gather, at almost
        no cost (a coarse velocity grid is 8 times smaller to store and
        write); other sizes take a gather of their own.
    max_memory : int, optional
        Bytes the splatting may take (estimated up front, see
        :mod:`sph2vdb.splat.budget`).  A frame whose estimate exceeds it is
        splatted in spatial blocks (:mod:`sph2vdb.splat.blocks`), with the same
        grids; one whose particles and tile topology alone exceed it raises
        :class:`~sph2vdb.splat.budget.OverBudget`.  None: no bound.
    block_tiles : int or (int, int, int), optional
        Splat in blocks of this many tiles a side (or per axis), whatever the
        estimate (multiples of the velocity lattice's stride).
    scratch : str, optional
        Folder of the temporary files that hold a blocked frame's finished tiles
        (unnamed, gone with the grids; default the system's temporary folder).  In
        blocks, the grids returned map those files instead of holding their values:
        put it on a disk, not a memory-backed ``/tmp``.
    tank : sequence of ConvexWall
        The walls the fluid meets (:mod:`sph2vdb.splat.walls`): the particles
        near them are mirrored across them, the surface is cut flat at their
        faces and the fog is 0 beyond them.  Empty: the particles alone.

    Returns
    -------
    dict of str to SparseGrid
        ``"surface"``, ``"density"``, ``"velocity"`` and attribute grids, as asked.

    Examples
    --------
    >>> import numpy as np
    >>> g = np.arange(10) * 0.01
    >>> pos = np.stack(np.meshgrid(g, g, g), -1).reshape(-1, 3)
    >>> grids = splat_frame(pos, voxel_size=0.005, h=0.01, volumes=1e-6,
    ...                     velocity=np.zeros_like(pos))
    >>> sorted(grids)
    ['density', 'surface', 'velocity']
    """
    positions = _as_positions(positions)
    if tank:
        positions, volumes, velocity, attributes = _with_ghosts(
            tank, positions, volumes, velocity, attributes, h
        )
    return _splat(
        positions,
        volumes,
        voxel_size=voxel_size,
        h=h,
        kernel=kernel,
        velocity=velocity,
        attributes=attributes,
        surface=surface,
        half_width=half_width,
        smoothing=smoothing,
        particle_radius=particle_radius,
        density=density,
        velocity_voxel_size=velocity_voxel_size,
        denoise=denoise,
        fill_bubbles=fill_bubbles,
        max_memory=max_memory,
        block_tiles=block_tiles,
        scratch=scratch,
        tank=tuple(tank),
    )


def compile_gather(*, voxel_size, kernel, surface, velocity_voxel_size=None, attributes=0) -> None:
    """Compile (or load from Numba's cache) the gather :func:`splat_frame` runs with these settings.

    On one tile that no particle reaches, so without binning any: the first run's
    warm-up compiles it in a process of its own while the converter compiles the binning.
    ``attributes`` is the number of attribute grids.  A velocity voxel off the lattice of
    ``voxel_size`` (a gather of its own at run time) compiles nothing here.
    """
    stride, _ = _velocity_lattice(voxel_size, velocity_voxel_size)
    if stride == 0:
        return
    method = NO_SURFACE if surface is None else SURFACES[surface]
    gather(*placeholder_call(kernel_id(kernel), _shared_gather_method(method), stride, attributes))


def _shared_gather_method(method: int) -> int:
    """The level set the shared gather makes: none for ellipsoids (a gather of their own)."""
    return NO_SURFACE if method == ANISOTROPIC else method


def ghost_reach(h) -> float:
    """How far beyond a wall's face the ghosts go (world units): the kernel's support.

    Every voxel on the water's side of the face then sums the kernels of water going on
    through the wall; beyond the face the cut replaces what they give (a band and its
    redistancing read there gave the same surface, at 1.5 times the ghosts).
    """
    return SUPPORT * h


def _wall_margin(h, voxel_size, reach: Reach) -> float:
    """How far beyond the walls the ghosts reach the grids: their own reach, a kernel, the band."""
    return ghost_reach(h) + (reach.support + reach.cap) * voxel_size


def _with_ghosts(tank, positions, volumes, velocity, attributes, h):
    """The particles and their ghosts across the walls (:func:`sph2vdb.splat.walls.with_ghosts`)."""
    reach = ghost_reach(h)
    if velocity is not None:
        velocity = np.asarray(velocity, np.float32).reshape(len(positions), 3)
    spacing = float(np.cbrt(np.mean(volumes, dtype=np.float64)))
    positions, volumes, velocity, attributes = walls.with_ghosts(
        tank, positions, volumes, velocity, attributes, reach, spacing
    )
    return np.ascontiguousarray(positions, np.float32), volumes, velocity, attributes


def plan_frame(positions: np.ndarray, **settings) -> budget.Plan:
    """How :func:`splat_frame` would splat these particles with these settings.

    Takes :func:`splat_frame`'s arguments (``velocity`` and ``attributes`` may
    be stand-ins of the right length: only their presence and count matter) and
    estimates the memory without splatting: a :class:`~sph2vdb.splat.budget.Plan`,
    or :class:`~sph2vdb.splat.budget.OverBudget` when ``max_memory`` cannot hold it.
    """
    settings = {"kernel": "wendland", "surface": "zhu-bridson", "half_width": 3,
                "smoothing": 0, "particle_radius": None, "density": True,
                "denoise": DENOISE, "velocity": None, "attributes": None, "tank": (),
                **settings}  # fmt: skip
    positions, volumes = _as_positions(positions), settings.pop("volumes")
    if settings["tank"]:
        positions, volumes, settings["velocity"], settings["attributes"] = _with_ghosts(
            settings["tank"], positions, volumes, settings["velocity"], settings["attributes"],
            settings["h"],
        )  # fmt: skip
    return _splat(positions, volumes, plan_only=True, **settings)


def _splat(
    positions,
    volumes,
    *,
    voxel_size,
    h,
    kernel,
    velocity,
    attributes,
    surface,
    half_width,
    smoothing,
    particle_radius,
    density,
    velocity_voxel_size=None,
    denoise=0.0,
    fill_bubbles=0.0,
    mean_volume=None,
    max_memory=None,
    block_tiles=None,
    scratch=None,
    plan_only=False,
    tank=(),
):
    _check_common(voxel_size, h)
    if not 0 <= denoise <= bandfilter.MAX_SIGMA:
        raise ValueError(f"denoise must be between 0 and {bandfilter.MAX_SIGMA} voxels")
    if not (fill_bubbles >= 0 and np.isfinite(fill_bubbles)):
        raise ValueError("fill_bubbles must be a finite volume >= 0")
    n = len(positions)
    kind = kernel_id(kernel)
    if surface is not None and surface not in SURFACES:
        raise ValueError(f"unknown surface method {surface!r}; choose one of {sorted(SURFACES)}")
    method = NO_SURFACE if surface is None else SURFACES[surface]
    if method != NO_SURFACE and half_width < 1:
        raise ValueError("half_width must be at least 1 voxel")
    vol = _per_particle(volumes, n, "volumes")
    if (vol <= 0).any() or not np.isfinite(vol).all():
        raise ValueError("volumes must be positive and finite")
    attributes = dict(attributes or {})
    h_vox = h / voxel_size
    if mean_volume is None:
        mean_volume = float(vol.mean(dtype=np.float64)) if n else voxel_size**3
    spacing = float(np.cbrt(mean_volume)) / voxel_size
    reach = band_reach(kernel, method, h_vox, spacing, half_width, particle_radius, voxel_size)
    support, pad, radius, shift, cap = reach

    velocity = None if velocity is None else np.asarray(velocity, np.float32).reshape(n, 3)
    stride, velocity_voxel = _velocity_lattice(voxel_size, velocity_voxel_size)
    if plan_only or (n and (max_memory or block_tiles)):
        widest = velocity_voxel / voxel_size if velocity is not None else 1.0
        unit = stride if velocity is not None and stride > 1 else 1
        margin = blocks.halo(*reach[:2], cap, denoise, smoothing, surface=method >= 0,
                             widest_voxel=max(widest, 1.0), fill=bool(fill_bubbles))  # fmt: skip
        if method == ANISOTROPIC:  # the kernels near the owned tiles see whole neighbourhoods
            margin += int(math.ceil(anisotropy.RADIUS * h_vox))
        if block_tiles is None:
            per_tile = budget.tile_bytes(
                surface=method >= 0,
                velocity_stride=0 if velocity is None else max(stride, 1),
                attributes=len(attributes),
                ring=reach_of(max(pad, support))[0],
            )
            plan = budget.plan(positions, voxel_size, pad=pad, halo=margin, per_tile=per_tile,
                               attributes=len(attributes), bound=max_memory or 1 << 62,
                               unit=unit, estimate=plan_only)  # fmt: skip
            if plan_only:
                return plan
            block_tiles = plan.block_tiles
        elif np.any(np.asarray(block_tiles) % unit) or np.any(np.asarray(block_tiles) < 1):
            raise ValueError(f"block_tiles must be multiples of the velocity stride {unit}")
        if block_tiles is not None:
            return _in_blocks(
                positions, vol, velocity, attributes, block_tiles, margin, pad,
                voxel_size=voxel_size, h=h, kernel=kernel, surface=surface,
                half_width=half_width, smoothing=smoothing, particle_radius=particle_radius,
                density=density, velocity_voxel_size=velocity_voxel_size, denoise=denoise,
                fill_bubbles=fill_bubbles, mean_volume=mean_volume, scratch=scratch, tank=tank,
            )  # fmt: skip
    if n == 0:
        with_velocity = velocity is not None
        return _empty(
            voxel_size, method, half_width, with_velocity, attributes, density, velocity_voxel
        )
    apart = None
    if velocity is not None and stride == 0:  # not a lattice of this gather: a gather of its own
        apart = _splat(
            positions,
            volumes,
            voxel_size=velocity_voxel,
            h=h,
            kernel=kernel,
            velocity=velocity,
            attributes=None,
            surface=None,
            half_width=0,
            smoothing=0,
            particle_radius=None,
            density=False,
            mean_volume=mean_volume,
        )["velocity"]
        velocity = None
        stride = 1

    kernels = None
    if method == ANISOTROPIC:
        kernels, far = _ellipsoid_kernels(positions, h, mean_volume, voxel_size)
        pad = max(support, far + cap + 1.0)  # this frame's own, within band_reach's bound
    order, u, ranges, coords, table, ring, n_near = layout(positions, voxel_size, pad, support)
    t = len(coords)
    _, first, last = reach_of(support)
    # per-particle inputs in the sorted order, so that tiles read them in runs, not at random
    names = list(attributes)
    attrs = np.empty((n, len(names)), np.float32)
    for a, key in enumerate(names):
        values = _per_particle(attributes[key], n, key)
        attrs[:, a] = values[order] if len(values) > 1 else values
    vel_in = np.zeros((0, 3), np.float32) if velocity is None else take_rows(velocity, order)
    if len(vol) > 1:
        vol = vol[order]
    # the kernel's normalisation over the voxel volume (both shapes are 1 at q = 0)
    norm = centre_value(kind, h_vox) / voxel_size**3
    # fog arrays hold the kernel-reached tiles only; the level set holds them all
    dens = np.empty((n_near, TILE, TILE, TILE), np.float32)
    phi = np.empty((t if method >= 0 else 0, TILE, TILE, TILE), np.float32)
    side = TILE // stride
    vel_out = np.empty((n_near if velocity is not None else 0, side, side, side, 3), np.float32)
    attr_out = np.empty((len(names), n_near, TILE, TILE, TILE), np.float32)
    # chunks handed out as threads come free: a thread slowed by other work holds up less
    shared = _shared_gather_method(method)
    gather(
        Lookup(coords, table, ranges, ring, first, last),
        Particles(u, vol, vel_in, attrs),
        Splatting(norm, stride, h_vox, kind, shared, radius, face_slope(kernel, h_vox), cap),
        Outputs(dens, phi, vel_out, attr_out),
    )
    if kernels is not None:
        centres, inverse, scale, stretch = (np.ascontiguousarray(a[order]) for a in kernels)
        lookup = Lookup(coords, table, ranges, ring, *reach_of(far)[1:])
        weight = (vol * np.float32(norm) * scale).astype(np.float32)
        reach_vox = np.float32(SUPPORT * h_vox) * stretch
        centres *= np.float32(1.0 / voxel_size)  # in voxels, as the binning's positions
        inverse *= np.float32(1.0 / h_vox)
        profile = flat_face_profile(kernel, round(h_vox / spacing, 6), anisotropy.LAMBDA)
        colour = profile.colour.astype(np.float32)
        height = (profile.height * spacing).astype(np.float32)  # in voxels
        raw_level_set(lookup, centres, inverse, weight, reach_vox, colour, height, kind, phi)
        del centres, inverse, scale, stretch, weight, reach_vox, kernels
    del u, order, attrs, vel_in

    origins = coords * TILE
    grids = {}
    if method >= 0:
        table = levelset.neighbour_table(coords)
        tiles, phi, table = levelset.band_domain(phi, table, cap)  # drops the full raw array
        grids["surface"] = _surface(
            phi, table, origins[tiles], voxel_size, half_width, cap, shift, smoothing, denoise,
            tank, _wall_margin(h, voxel_size, reach), fill_bubbles / voxel_size**3,
        )  # fmt: skip
    del phi
    near = origins[:n_near]  # the leading tiles are those a kernel reaches
    if tank:  # no fog in the walls (the tiles stay: a blocked frame orders by them)
        cut, beyond = walls.clip_values(
            tank, near, voxel_size, 0.0, _wall_margin(h, voxel_size, reach)
        )
        dens[cut] = np.where(beyond > 0, np.float32(0), dens[cut])
    if density:
        grids["density"] = SparseGrid("density", voxel_size, near, dens, 0.0, FOG_VOLUME)
    if velocity is not None:
        vel_origins = near
        if stride > 1:
            vel_origins, vel_out = _coarse_tiles(near, vel_out, stride)
        grids["velocity"] = SparseGrid(
            "velocity", velocity_voxel, vel_origins, vel_out, 0.0, UNKNOWN
        )
    elif apart is not None:
        grids["velocity"] = apart
    for a, key in enumerate(names):
        grids[key] = SparseGrid(key, voxel_size, near, attr_out[a])
    return grids


class Reach(NamedTuple):
    """How far a frame's grids reach beyond its particles, in voxels."""

    support: float  # the kernel's support 2 h
    pad: float  # the farthest tile computed: the support or the band's outer edge
    radius: float  # the raw level set's particle radius
    shift: float  # the level set's final offset (spheres), 0 otherwise
    cap: float  # the band's half width in the redistancing, shift included


def band_reach(kernel, method, h_vox, spacing, half_width, particle_radius, voxel_size) -> Reach:
    """The :class:`Reach` of a level-set ``method`` (``spacing``: the mean ``dp`` in voxels)."""
    support = SUPPORT * h_vox
    shift = 0.0
    if method == ZHU_BRIDSON:
        if particle_radius:
            radius = particle_radius / voxel_size
        else:
            radius = flat_face_calibration(kernel, round(h_vox / spacing, 6))[0] * spacing
        reach = max(radius, 0.5 * spacing) + half_width
    elif method == ANISOTROPIC:
        radius = 0.0
        profile = flat_face_profile(kernel, round(h_vox / spacing, 6), anisotropy.LAMBDA)
        shift = -profile.depth * spacing  # outwards
        # the kernels' farthest reach: the longest axis, plus the farthest a centre can move
        bound = (SUPPORT * anisotropy.MAX_STRETCH + anisotropy.LAMBDA * anisotropy.RADIUS) * h_vox
        pad = max(support, bound + half_width - shift + 1.0)
        return Reach(support, pad, radius, shift, float(half_width) - shift)
    elif method == SPHERES:
        radius = particle_radius / voxel_size if particle_radius else spacing
        if radius >= support:
            raise ValueError("particle_radius must be below the kernel support 2 h")
        shift = flat_face_calibration(kernel, 1.0, round(radius / spacing, 6))[1] * spacing
        reach = radius + half_width
    else:
        radius = 0.0
        reach = 0.5 * spacing + half_width
    pad = max(support, reach + 1.0)
    return Reach(support, pad, radius, shift, float(half_width) + max(shift, 0.0))


def _ellipsoid_kernels(positions, h, mean_volume, voxel_size):
    """The particles' ellipsoidal kernels, and the farthest one reaches (voxels)."""
    kernels = anisotropy.ellipsoids(positions, h, float(np.cbrt(mean_volume)))
    moved = np.sqrt(((kernels.centres - positions) ** 2).sum(axis=1)).max()
    far = (SUPPORT * h * float(kernels.stretch.max()) + float(moved)) / voxel_size
    return kernels, far


def _in_blocks(positions, vol, velocity, attributes, block_tiles, margin, pad, *, density,
               scratch, **common):  # fmt: skip
    """The grids of :func:`_splat` computed block by block (see :mod:`sph2vdb.splat.blocks`)."""
    spill = blocks.Spill(scratch)
    for block, rows in blocks.split(positions, common["voxel_size"], block_tiles, margin, pad):
        grids = _splat(
            positions[rows],
            vol[rows] if len(vol) > 1 else vol[0],
            velocity=None if velocity is None else velocity[rows],
            attributes={k: _rows_of(v, rows) for k, v in attributes.items()},
            density=True,  # its tiles tell which surface tiles come first
            **common,
        )  # fmt: skip
        pieces = blocks.owned(grids, block, common["voxel_size"], block_tiles)
        del grids
        spill.add(pieces, [name for name in pieces if density or name != "density"])
        del pieces
    return spill.grids()


def _rows_of(values, rows):
    """The rows of a per-particle array; a scalar stays as it is."""
    values = np.asarray(values)
    return values[rows] if values.ndim and len(values) > 1 else values


def _velocity_lattice(voxel_size, velocity_voxel_size):
    """``(stride, voxel)`` of the velocity lattice.

    ``stride`` is 1, 2, 4 or 8 when the velocity voxel is that many gather
    voxels (within 1e-6), and 0 when it needs a gather of its own.
    """
    if velocity_voxel_size is None:
        return 1, voxel_size
    if not velocity_voxel_size > 0:
        raise ValueError("velocity_voxel_size must be positive")
    ratio = velocity_voxel_size / voxel_size
    stride = int(round(ratio))
    if stride in (1, 2, 4, 8) and abs(ratio - stride) < 1e-6 * stride:
        return stride, voxel_size * stride
    return 0, float(velocity_voxel_size)


def _coarse_tiles(origins, blocks, stride):
    """Tiles of the coarse lattice from the ``(8 / stride)^3`` blocks of the fine tiles.

    ``origins`` are the fine tiles' index origins; each fine tile's block holds
    the coarse voxels ``origin / stride + (0 .. 8 / stride - 1)``, so ``stride^3``
    fine tiles make one coarse tile.  Voxels no block covers are 0 (background).
    """
    side = TILE // stride
    start = origins // stride  # coarse index of each block's first voxel
    tile = (start // TILE) * TILE
    keys, which = np.unique(levelset.tile_keys(tile // TILE), return_inverse=True)
    slot = (start - tile) // side  # the block's place in its coarse tile, 0 .. stride - 1
    values = np.zeros((len(keys), stride, side, stride, side, stride, side, 3), np.float32)
    values[which.reshape(-1), slot[:, 0], :, slot[:, 1], :, slot[:, 2]] = blocks
    coarse = levelset.decode_keys(keys) * TILE
    return coarse, values.reshape(len(keys), TILE, TILE, TILE, 3)


def _surface(phi0, table, origins, voxel_size, half_width, cap, shift, smoothing, denoise=0.0,
             tank=(), margin=0.0, fill_voxels=0.0):  # fmt: skip
    """Redistance the raw level set of the band's tiles, keep those holding band voxels.

    The walls of ``tank`` cut it last (after any smoothing, which would round the cut).

    ``phi0`` and ``table`` come from :func:`sph2vdb.splat.levelset.band_domain`; values
    are returned in world units with everything beyond the band at the background.
    Pockets of up to ``fill_voxels`` are filled last, on the finished distance
    (the denoising can close a few), then redistanced again.
    """
    coords = origins // TILE  # the world lattice's checkerboard: the same in blocks
    phi = levelset.solve(phi0, table, cap, coords=coords)
    del phi0
    if denoise:
        phi = bandfilter.denoise(phi, table, cap, denoise)
        phi = levelset.solve(phi, table, cap, coords=coords)
    if smoothing:
        phi = levelset.smooth(phi, table, cap, smoothing, coords)
    # a missing tile counts as open air: band_domain keeps every tile within cap of the surface,
    # so a pocket that reaches one is wider than the band, and is kept anyway
    if fill_voxels and bubbles.fill(phi, table, fill_voxels, -cap):
        phi = levelset.solve(phi, table, cap, coords=coords)
    if shift:
        phi += np.float32(shift)
    if tank:
        cut, beyond = walls.clip_values(tank, origins, voxel_size, float(cap), margin)
        phi[cut] = np.maximum(phi[cut], beyond)
    band = np.abs(phi) < half_width
    keep = band.any(axis=(1, 2, 3))
    phi = phi[keep]
    phi *= np.float32(voxel_size)
    background = half_width * voxel_size
    phi[~band[keep]] = background  # beyond the band: exactly the background, so inactive
    return SparseGrid("surface", voxel_size, origins[keep], phi, background, LEVEL_SET, 0.0)


def _empty(voxel_size, method, half_width, with_velocity, attributes, density, velocity_voxel):
    """Grids of an empty frame: the same names, no tiles."""
    origins = np.zeros((0, 3), np.int64)
    scalar = np.zeros((0, TILE, TILE, TILE), np.float32)
    grids = {}
    if method >= 0:
        background = half_width * voxel_size
        grids["surface"] = SparseGrid("surface", voxel_size, origins, scalar, background, LEVEL_SET)
    if density:
        fog = scalar.copy()
        grids["density"] = SparseGrid("density", voxel_size, origins, fog, 0.0, FOG_VOLUME)
    if with_velocity:
        vector = np.zeros((0, TILE, TILE, TILE, 3), np.float32)
        grids["velocity"] = SparseGrid("velocity", velocity_voxel, origins, vector)
    for key in attributes:
        grids[key] = SparseGrid(key, voxel_size, origins, scalar.copy())
    return grids
