"""`brdf-fit scenes`: the comparison scenes and what each shows."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("scenes", help="list the render scenes")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from scenes.scene_defs import SCENES

    width = max(len(name) for name in SCENES)
    for spec in SCENES.values():
        print(f"{spec.name:<{width}}  {spec.description}")
    return 0
