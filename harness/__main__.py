"""``python -m harness``: the ``shbench`` command line."""

import sys

from .cli import run

sys.exit(run())
