"""`brdf-fit materials`: the catalog of stand-in materials."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "materials", help="list the stand-in materials (name, family, description)"
    )
    parser.add_argument("--spatial", action="store_true",
                        help="the spatially varying materials (name, model, description)")  # fmt: skip
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.spatial:
        from scenes.svbrdf.catalog import SV_MATERIALS

        width = max(len(name) for name in SV_MATERIALS)
        for m in SV_MATERIALS.values():
            maps = "maps + normal map" if m.normal_map else "maps"
            print(f"{m.name:<{width}}  {m.model:<14}  {maps:<17}  {m.description}")
        return 0
    from scenes.catalog import CATALOG

    width = max(len(name) for name in CATALOG)
    for material in CATALOG.values():
        print(f"{material.name:<{width}}  {material.family:<11}  {material.description}")
    return 0
