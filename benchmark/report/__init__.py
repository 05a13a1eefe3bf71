"""Reports of benchmark runs: tables shaped like the paper's, figures, Markdown, HTML and JSON.

``build_report(paths, ReportOptions(...))`` reads benchmark run dirs and single-run dirs and writes
``report.md``, ``report.html`` (self-contained) and ``report.json`` with the figures under
``figures/``.  Modules, one job each:

==================  ===================================================================
``model``           the loaded run, its records, :class:`ReportError`
``loading``         finding run dirs, reading config / log / summary / manifest, grouping
``stats``           mean, std (ddof=1), standard error, Welch's t-test
``labels``          names, labels, order and colours of teachers, experiments, levels
``analysis``        seed populations per group, finals, curves, tests against Random
``tables``          the paper-shaped tables and the pairwise tests, Markdown / HTML
``compare``         our cells beside the paper's (``--compare-paper``)
``figures``         curves, training returns, test-return heatmaps
``radar``           the radar chart relative to Random
``curriculum``      curriculum sample grids and GIFs
``document``        the report's blocks; ``markdown`` / ``html`` render them
``build``           orchestration and ``report.json``; ``cli`` the command line
==================  ===================================================================
"""

from .build import ReportOptions, ReportResult, build_report
from .model import ReportError

__all__ = ["ReportError", "ReportOptions", "ReportResult", "build_report"]
