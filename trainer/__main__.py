"""``python -m trainer``: the trainer's commands without the backend."""

import sys

from .cli import main

sys.exit(main())
