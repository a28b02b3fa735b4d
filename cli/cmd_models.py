"""`brdf-fit models`: the registered analytic models, their formulas and parameters."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("models", help="list the analytic models and their parameters")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from brdf import MODELS

    width = max(len(p.name) for m in MODELS.values() for p in m.parameters)
    for model in MODELS.values():
        print(f"{model.name}: {model.formula}")
        for p in model.parameters:
            kind = "RGB" if p.colour else "scalar"
            print(f"    {p.name:<{width}} {kind:<6} {p.range_text():<14} {p.description}")
    return 0
