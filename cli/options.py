"""Options shared by several subcommands, each defined and checked in one place.

Argument types raise `InvalidParameterError` (through the library's own checks), which the
CLI prints as one line with exit code 2. Nothing here imports JAX, Mitsuba or matplotlib.
"""

from __future__ import annotations

import argparse
import functools
import sys

from brdf import DEFAULT_MODELS, MODELS
from brdf.checks import BIN_POSITIONS, check_finite, check_integer, check_seed, check_stride
from brdf.errors import BRDFError
from fitting import METRICS, PRECISIONS, SOLVERS


def argument_type(parse):
    """An argparse type from a checker: its `BRDFError` message becomes argparse's message
    (argparse would otherwise replace a ValueError's text by "invalid ... value")."""

    @functools.wraps(parse)
    def checked(text: str):
        try:
            return parse(text)
        except BRDFError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return checked


@argument_type
def seed(text: str) -> int:
    return check_seed(_int("--seed", text))


@argument_type
def stride(text: str) -> int:
    return check_stride(_int("--stride", text))


def count(name: str, lower: int, upper: int | None = None):
    """An argparse type: an integer option in [lower, upper]."""

    def parse(text: str) -> int:
        return check_integer(name, _int(name, text), lower, upper)

    return argument_type(parse)


def finite(name: str, lower: float = float("-inf"), upper: float = float("inf")):
    """An argparse type: a finite number in [lower, upper]."""

    def parse(text: str) -> float:
        return check_finite(name, text, lower, upper)

    return argument_type(parse)


@argument_type
def spp(text: str) -> int:
    from scenes.settings import check_spp

    return check_spp(_int("--spp", text))


@argument_type
def resolution(text: str) -> tuple[int, int]:
    from scenes.settings import check_resolution

    return check_resolution(text)


def _int(name: str, text: str) -> int:
    try:
        return int(text)
    except ValueError:
        from brdf.errors import InvalidParameterError

        raise InvalidParameterError(f"{name} must be an integer, got {text!r}") from None


def add_fit_options(parser: argparse.ArgumentParser, *, grazing_default: str = "80") -> None:
    """The options of `fitting.FitOptions`; read them back with `fit_options`."""
    group = parser.add_argument_group("fit options")
    group.add_argument("--metric", default="ngan", help=f"one of {', '.join(METRICS)}")
    group.add_argument("--solver", default="auto",
                       help=f"one of {', '.join(SOLVERS)}")  # fmt: skip
    group.add_argument("--restarts", type=count("--restarts", 0, 1000), default=2,
                       help="seeded restarts besides the data-driven start (default 2)")  # fmt: skip
    group.add_argument("--max-steps", type=count("--max-steps", 1, 10**6), default=256)
    group.add_argument("--precision", default="float64", help=" or ".join(PRECISIONS))
    group.add_argument("--standard-errors", action="store_true",
                       help="add Gauss-Newton standard errors")  # fmt: skip
    group.add_argument("--grazing-cutoff", type=finite("--grazing-cutoff", 0.0, 90.0),
                       default=None, metavar="DEG",
                       help=f"exclude theta_i or theta_o above DEG (default {grazing_default})")  # fmt: skip


def fit_options(args: argparse.Namespace, *, grazing_default: float = 80.0):
    """The `fitting.FitOptions` of the parsed fit options (and --seed)."""
    from fitting.options import FitOptions

    cutoff = grazing_default if args.grazing_cutoff is None else args.grazing_cutoff
    return FitOptions(
        metric=args.metric, solver=args.solver, grazing_cutoff_deg=cutoff,
        max_steps=args.max_steps, restarts=args.restarts, seed=args.seed,
        precision=args.precision, standard_errors=args.standard_errors,
    )  # fmt: skip


def models_help() -> str:
    """The help of a --models option: the registry's default models, then the others."""
    others = ", ".join(name for name in MODELS if name not in DEFAULT_MODELS)
    return (
        f"comma-separated models (default: {','.join(DEFAULT_MODELS)}; also {others}: "
        "see `brdf-fit models`)"
    )


def add_data_options(parser: argparse.ArgumentParser) -> None:
    """How MERL data are turned into samples: --bin-position and --stride."""
    parser.add_argument("--bin-position", choices=BIN_POSITIONS, default=None,
                        help="where each MERL cell's pair sits: centre or edge (default: the "
                        "table's sidecar, else centre)")  # fmt: skip
    parser.add_argument("--stride", type=stride, default=1,
                        help="use every K-th MERL cell per axis, 1 to 45 (default 1)")  # fmt: skip


def add_seed(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=seed, default=0, help="random seed, 0 to 2^32-1 (default 0)")


def add_render_options(parser: argparse.ArgumentParser, *, spp_default: int, size: str) -> None:
    parser.add_argument("--spp", type=spp, default=spp_default,
                        help=f"samples per pixel, 1 to 65536 (default {spp_default})")  # fmt: skip
    parser.add_argument("--resolution", type=resolution, default=size,
                        help=f"WxH, each 1 to 8192 (default {size})")  # fmt: skip


def render_settings(args: argparse.Namespace):
    from scenes.settings import RenderSettings

    return RenderSettings(args.spp, args.resolution, args.seed)


def add_cluster_options(parser: argparse.ArgumentParser, *, fits: bool = False) -> None:
    """Where the tasks run: --workers N (a local cluster) or --scheduler ADDRESS; for a
    command that fits (`fits`), also the workers' --cache-dir and --send-data. Read back
    with `cluster`."""
    group = parser.add_argument_group("cluster (Dask.distributed; default: in this process)")
    where = group.add_mutually_exclusive_group()
    where.add_argument("--workers", type=count("--workers", 1, 1024), default=None, metavar="N",
                       help="start a local cluster of N worker processes, one thread each")  # fmt: skip
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="use a running Dask scheduler (e.g. tcp://host:8786)")  # fmt: skip
    if fits:
        group.add_argument("--cache-dir", default=None, metavar="DIR",
                           help="compilation caches, the workers' too (default: each "
                           "process's ~/.cache/brdf-fit)")  # fmt: skip
        group.add_argument("--send-data", action="store_true",
                           help="read the data here and send the arrays to the workers "
                           "(default: each worker reads its files, measures its materials)")  # fmt: skip


def cluster(args: argparse.Namespace):
    """A context manager giving the `distributed.Client` of --workers / --scheduler, or None
    (in this process, no Dask imported); it closes the cluster it started."""
    from studies.cluster.tasks import open_client

    return open_client(args.workers, args.scheduler)


def progress_bar(total: int, *, quiet: bool, unit: str):
    """A tqdm bar on a terminal; None when quiet, for a single step, or when stderr is not a
    terminal (so nothing but the error line reaches a log)."""
    if quiet or total <= 1 or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, file=sys.stderr, leave=False)
