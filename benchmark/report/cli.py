"""``tma bench report RUN_DIR...`` / ``python -m benchmark.report RUN_DIR...``: write a report.

    python -m benchmark.report runs/bench-1 runs/sac-extra --out /tmp/report --compare-paper

Accepts benchmark run dirs (``manifest.json``) and single-run dirs (``config.json`` + ``log.jsonl``),
found recursively.  Bad input prints one line on stderr and exits 2; warnings (a half-written last
log line skipped) go to stderr too; the last line on stdout names the written report.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from .build import CURRICULUM_MODES, ReportOptions, build_report
from .model import ReportError


def _positive_int(text: str) -> int:
    try:
        value = int(float(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a step count: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError("must be >= 0")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR",
                        help="benchmark run dirs and/or single-run dirs (searched recursively)")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default: <first RUN_DIR>/report)")
    parser.add_argument("--experiment", default=None,
                        help="experiment of single runs without a bench block (default: inferred from their "
                             "config, else stump_tracks)")
    parser.add_argument("--at-step", type=_positive_int, default=None,
                        help="take final values at the last evaluation at or before this step (e.g. 5e6)")
    parser.add_argument("--compare-paper", action="store_true",
                        help="put the paper's published mean/std beside our cells")
    parser.add_argument("--curriculum", choices=CURRICULUM_MODES, default="first",
                        help="curriculum figures for the first seed of each group (default), every run, or none")
    parser.add_argument("--no-figures", action="store_true", help="tables and numbers only")
    parser.add_argument("--dpi", type=int, default=100, help="resolution of the figures (default 100)")


def run_from_args(args: argparse.Namespace) -> int:
    options = ReportOptions(out=args.out, experiment=args.experiment, at_step=args.at_step,
                            compare_paper=args.compare_paper, curriculum=args.curriculum,
                            figures=not args.no_figures, dpi=args.dpi)
    try:
        result = build_report(args.run_dirs, options)
    except ReportError as e:
        print(f"tma bench report: {e}", file=sys.stderr)
        return 2
    skipped = sum(r["skipped_lines"] for r in result.data["runs"])
    if skipped:
        runs = sum(1 for r in result.data["runs"] if r["skipped_lines"])
        print(f"tma bench report: warning: skipped {skipped} corrupt trailing log line(s) in {runs} run(s) "
              "(records being written)", file=sys.stderr)
    counts = result.data["counts"]
    print(f"{counts['runs']} runs ({counts['finished']} finished, {counts['in_progress']} in progress, "
          f"{counts['not_started']} not started), {len(result.figures)} figures")
    print(f"report: {result.markdown} {result.html} {result.json}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmark.report", description="report of benchmark runs")
    add_arguments(parser)
    return run_from_args(parser.parse_args(argv))
