"""``python -m benchmark.proxy``: see :mod:`benchmark.proxy.cli`."""
import sys

from .cli import main

sys.exit(main())
