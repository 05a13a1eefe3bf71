"""``python -m benchmark.report``: see :mod:`benchmark.report.cli`."""
import sys

from .cli import main

sys.exit(main())
