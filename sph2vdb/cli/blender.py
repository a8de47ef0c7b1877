"""What ``render`` and ``export-usd`` share on the command line: their failures as exit statuses."""

from __future__ import annotations

import sys
from collections.abc import Callable

from ..blender.job import ChildError
from ..errors import Sph2VdbError


def run_blender(command: str, call: Callable[[], list]) -> tuple[int, list | None]:
    """``(0, call())``, or ``(status, None)`` with the one-line reason printed to stderr.

    2 for bad option syntax (a ``ValueError``, e.g. the resolution), the child's own status
    for a failed Blender child, 1 for any other :class:`Sph2VdbError`.
    """
    try:
        return 0, call()
    except ValueError as exc:
        print(f"sph2vdb {command}: {exc}", file=sys.stderr)
        return 2, None
    except ChildError as exc:
        print(f"sph2vdb: {exc}", file=sys.stderr)
        return exc.status, None
    except Sph2VdbError as exc:
        print(f"sph2vdb: {exc}", file=sys.stderr)
        return 1, None
