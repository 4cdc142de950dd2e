"""``python -m backend``: the ``avnav`` command."""

import sys

from .cli import main

sys.exit(main())
