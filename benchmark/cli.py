"""``tma bench ...`` and ``tma demo``: the benchmark entry points."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    demo = sub.add_parser("demo", help="daemon + synthetic students on loopback, ADR vs Random")
    from . import demo as demo_mod
    demo_mod.add_arguments(demo)
    demo.set_defaults(func=demo_mod.run_from_args)
