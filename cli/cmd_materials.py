"""`brdf-fit materials`: the catalog of stand-in materials."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "materials", help="list the stand-in materials (name, family, description)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from scenes.catalog import CATALOG

    width = max(len(name) for name in CATALOG)
    for material in CATALOG.values():
        print(f"{material.name:<{width}}  {material.family:<11}  {material.description}")
    return 0
