"""``python -m sph2vdb.cli``: the same command as ``sph2vdb`` and ``python -m sph2vdb``."""

import sys

from . import main

sys.exit(main())
