"""Conversion settings: what the user chose, and the defaults the data decides once per sequence."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field

from ..errors import InputError
from ..frame import ParticleFrame
from ..io.spacing import particle_spacing
from ..output_layout import DEFAULT_NAME, name_problem

SURFACE_METHODS = ("zhu-bridson", "spheres", "colour-field", "anisotropic")
VELOCITY_MODES = ("auto", "require", "off")
WALL_MODES = ("auto", "off")


@dataclass
class ConvertSettings:
    """Everything that decides the grids of a conversion.

    ``None`` means "derive from the data": the first frame (or its case XML)
    decides, and the value then holds for the whole sequence.

    Attributes
    ----------
    dp : float or None
        Particle spacing in metres (case XML, else (Mass/rho0)^(1/3), else
        nearest-neighbour distance in the first frame).
    voxel_size : float or None
        Voxel edge in metres; default dp / 2.
    velocity_voxel_size : float or None
        Voxel edge of the velocity grid in metres; default 2 x voxel_size.
        Motion blur needs no finer velocity, and the grid is then 8 times
        smaller to store and write; set it to voxel_size for the full lattice.
    smoothing_length : float or None
        Splatting kernel h in metres (support 2 h); default dp.  This is a
        rendering setting, not the solver's h, which is much larger.
    particle_radius : float or None
        Sphere radius for the ``spheres`` surface and the Zhu-Bridson radius;
        default the splatter's own (about dp).
    kernel : {"wendland", "cubic"}
    surface : {"zhu-bridson", "spheres", "colour-field"}
    half_width : int
        Narrow-band half width of the level set, in voxels.
    smoothing : int
        Mean-curvature smoothing passes on the level set (after the denoising).
    surface_denoise : float or None
        Width in voxels (Gaussian sigma, 0 to 4; 0 turns it off) of the level
        set's denoising filter, :func:`sph2vdb.splat.bandfilter.denoise`; default 0
        for the ``anisotropic`` surface (its kernels already flatten calm water,
        and the filter would open its thin sheets), else 3
        (1.5 dp at the default voxel), which flattens a still pool's top to
        under 1 degree of tilt while no value of the level set changes by more
        than half a voxel (so thin sheets and small drops stay).
    fill_bubbles : float
        Air pockets enclosed by water up to this volume, in particle volumes
        (dp^3), are filled in the level set (:mod:`sph2vdb.splat.bubbles`);
        0 keeps them all.
    attributes : tuple of str
        Particle arrays to write as extra float grids (e.g. ``Press``).
    velocity : {"auto", "require", "off"}
        ``auto`` writes a velocity grid when the files have velocities and warns
        otherwise; ``require`` makes a missing velocity an error.
    particles : str
        Which DualSPHysics particles to convert (``fluid`` by default).
    half : bool
        Store floats as 16-bit halves.
    compress : bool
        Write Blosc-compressed files through OpenVDB (smaller, slower to write);
        the grids are the same, so frames written either way can be mixed.
    name : str
        Output file prefix: ``NAME_0000.vdb``.
    walls : {"auto", "off"}
        ``auto`` makes the water meet the walls of a DualSPHysics case's tank and
        its fixed obstacles (GenCase's outlines, :mod:`sph2vdb.pipeline.walls`):
        particles mirrored across them and the surface cut flat at their faces;
        without a case nothing changes.  ``off``: the particles alone.
    max_memory : int or None
        Bytes one frame's splatting may take, estimated before it starts
        (:mod:`sph2vdb.splat.budget`); None: half of the memory of the machine
        converting the frame.  A frame over it is converted in spatial blocks
        with the same grids; one whose particles and tile topology alone would
        exceed it is refused.
        How a frame is computed, not what it holds: not compared with earlier runs.
    """

    dp: float | None = None
    voxel_size: float | None = None
    velocity_voxel_size: float | None = None
    smoothing_length: float | None = None
    particle_radius: float | None = None
    kernel: str = "wendland"
    surface: str = "zhu-bridson"
    half_width: int = 3
    smoothing: int = 0
    surface_denoise: float | None = None
    fill_bubbles: float = 0.0
    attributes: tuple[str, ...] = ()
    velocity: str = "auto"
    particles: str = "fluid"
    half: bool = False
    compress: bool = False
    name: str = DEFAULT_NAME
    walls: str = "auto"
    max_memory: int | None = None
    dp_source: str = field(default="user", compare=False)

    def validate(self) -> None:
        """Raise ValueError for settings that cannot work."""
        if self.surface not in SURFACE_METHODS:
            raise ValueError(
                f"surface method must be one of {SURFACE_METHODS}, not {self.surface!r}"
            )
        if self.velocity not in VELOCITY_MODES:
            raise ValueError(f"velocity must be one of {VELOCITY_MODES}, not {self.velocity!r}")
        if self.walls not in WALL_MODES:
            raise ValueError(f"walls must be one of {WALL_MODES}, not {self.walls!r}")
        if self.kernel not in ("wendland", "cubic"):
            raise ValueError(f"kernel must be 'wendland' or 'cubic', not {self.kernel!r}")
        for name in (
            "dp",
            "voxel_size",
            "velocity_voxel_size",
            "smoothing_length",
            "particle_radius",
        ):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, not {value}")
        if self.half_width < 1:
            raise ValueError("half_width must be at least 1 voxel")
        if self.smoothing < 0:
            raise ValueError("smoothing must be 0 or more passes")
        if self.surface_denoise is not None and not 0 <= self.surface_denoise <= 4:
            raise ValueError(
                f"surface_denoise must be between 0 and 4 voxels, not {self.surface_denoise}"
            )
        if not (math.isfinite(self.fill_bubbles) and self.fill_bubbles >= 0):
            raise ValueError(
                f"fill_bubbles must be a finite volume >= 0 in dp^3, not {self.fill_bubbles}"
            )
        if self.max_memory is not None and not (
            isinstance(self.max_memory, int) and self.max_memory > 0
        ):
            raise ValueError(f"max_memory must be a number of bytes > 0, not {self.max_memory!r}")
        problem = name_problem(self.name)
        if problem:
            raise ValueError(f"name {problem}, not {self.name!r}")

    def resolved(self, first: ParticleFrame) -> ConvertSettings:
        """Return a copy with every data-derived default filled in from the first frame."""
        self.validate()
        out = dataclasses.replace(self, attributes=tuple(self.attributes))
        if out.dp is None:
            try:
                out.dp, out.dp_source = particle_spacing(first)
            except ValueError as exc:
                raise InputError(
                    first.source, f"cannot estimate the particle spacing: {exc}"
                ) from exc
            if not (math.isfinite(out.dp) and out.dp > 0):
                raise InputError(
                    first.source,
                    f"cannot estimate the particle spacing ({out.dp:g} m: the particles lie at "
                    "one point); give --dp",
                )
        if out.voxel_size is None:
            out.voxel_size = out.dp / 2.0
        if out.velocity_voxel_size is None:
            out.velocity_voxel_size = 2.0 * out.voxel_size
        if out.smoothing_length is None:
            out.smoothing_length = out.dp
        if out.surface_denoise is None:
            from ..splat import DENOISE

            out.surface_denoise = 0.0 if out.surface == "anisotropic" else DENOISE
        return out

    def to_dict(self) -> dict:
        """Plain dict for the manifest (attributes as a list)."""
        data = dataclasses.asdict(self)
        data["attributes"] = list(self.attributes)
        return data

    @classmethod
    def from_dict(cls, data: dict) -> ConvertSettings:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown settings: {', '.join(unknown)}")
        data = dict(data)
        if "attributes" in data:
            data["attributes"] = tuple(data["attributes"])
        return cls(**data)


def load_config(path: str) -> dict:
    """Read a TOML file of ConvertSettings fields (dashes allowed), [convert] or top level."""
    try:
        with open(path, "rb") as handle:
            data = tomllib.load(handle)
    except OSError as exc:
        raise InputError(path, f"cannot be read ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, f"is not valid TOML ({exc})") from exc
    data = data.get("convert", data)
    return {key.replace("-", "_"): value for key, value in data.items()}
