"""The installed version of sph2vdb, for metadata and ``--version`` (no other imports)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("sph2vdb")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+source"

CREATOR = f"sph2vdb {__version__}"  # never "Houdini...": Blender would rotate the file as Y-up
