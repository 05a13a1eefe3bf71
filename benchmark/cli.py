"""``tma demo`` and ``tma bench proxy|run|worker|list|report``: the benchmark entry points."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    demo = sub.add_parser("demo", help="daemon + env worker + SAC student on loopback, with a report (--synthetic: ADR vs Random in seconds)")
    from . import demo as demo_mod
    demo_mod.add_arguments(demo)
    demo.set_defaults(func=demo_mod.run_from_args)

    bench = sub.add_parser("bench", help="benchmarks of the teachers")
    bench_sub = bench.add_subparsers(dest="bench_command", required=True)
    proxy = bench_sub.add_parser("proxy", help="the paper's Stump Tracks challenges with synthetic students")
    from .proxy import cli as proxy_cli
    proxy_cli.add_arguments(proxy)
    proxy.set_defaults(func=proxy_cli.run_from_args)

    from .launcher import cli as launcher_cli
    run = bench_sub.add_parser("run", help="run catalogue experiments: one daemon, seeds as student processes")
    worker = bench_sub.add_parser("worker", help="take and run pending seeds of a run dir (compose replicas)")
    listing = bench_sub.add_parser("list", help="the experiment catalogue")
    status = bench_sub.add_parser("status", help="where each run of a benchmark run dir stands")
    launcher_cli.add_arguments(run, worker, listing, status)

    from .report import cli as report_cli
    report = bench_sub.add_parser("report", help="tables, statistics and figures of benchmark runs")
    report_cli.add_arguments(report)
    report.set_defaults(func=report_cli.run_from_args)
