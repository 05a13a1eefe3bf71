"""``tma bench proxy ...`` and ``tma demo``: the benchmark entry points."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    demo = sub.add_parser("demo", help="daemon + synthetic students on loopback, ADR vs Random")
    from . import demo as demo_mod
    demo_mod.add_arguments(demo)
    demo.set_defaults(func=demo_mod.run_from_args)

    bench = sub.add_parser("bench", help="benchmarks of the teachers")
    bench_sub = bench.add_subparsers(dest="bench_command", required=True)
    proxy = bench_sub.add_parser("proxy", help="the paper's Stump Tracks challenges with synthetic students")
    from .proxy import cli as proxy_cli
    proxy_cli.add_arguments(proxy)
    proxy.set_defaults(func=proxy_cli.run_from_args)
