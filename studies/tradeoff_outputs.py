"""The tradeoff study's outputs: tradeoff.csv, tradeoff.md and the Pareto plot tradeoff.png."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import asdict, fields

import numpy as np

from brdf.outputs import prepare_output_dir, write_figure_png, write_text_atomic

from .tradeoff import TradeoffPoint

COLUMNS = tuple(f.name for f in fields(TradeoffPoint))


def _fmt(value: object) -> str:
    if isinstance(value, bool):
        return "yes" if value else ""
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else "-"
    return str(value)


def tradeoff_csv(points: Sequence[TradeoffPoint]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for p in points:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in asdict(p).items()})
    return buffer.getvalue()


MD_COLUMNS = (
    ("sweep", "sweep"), ("setting", "label"), ("fitted samples", "n_samples"),
    ("fit time (s)", "fit_time_s"), ("compile (s)", "compile_s"), ("iterations", "iterations"),
    ("status", "status"), ("full-table loss", "full_loss"), ("render RMSE", "render_rmse"),
    ("PSNR (dB)", "render_psnr"), ("Pareto (loss)", "pareto_loss"),
    ("Pareto (render)", "pareto_render"),
)  # fmt: skip


def tradeoff_markdown(points: Sequence[TradeoffPoint]) -> str:
    lines = [
        "| " + " | ".join(h for h, _ in MD_COLUMNS) + " |",
        "|" + "|".join("---" for _ in MD_COLUMNS) + "|",
    ]
    for p in points:
        lines.append("| " + " | ".join(_fmt(getattr(p, k)) for _, k in MD_COLUMNS) + " |")
    return "\n".join(lines) + "\n"


SWEEP_MARKERS = {"base": "*", "density": "o", "precision": "s", "solver": "D",
                 "max_steps": "^", "spp": "v"}  # fmt: skip


def plot_pareto(
    ax,
    points: Sequence[TradeoffPoint],
    *,
    y: str = "full_loss",
    front: str = "pareto_loss",
    annotate: bool = True,
):
    """Scatter fit time (x) against `y`, log axes, one marker per sweep; the Pareto front
    (`front` flags) drawn as a step line with ringed points. Returns `ax`."""  # fmt: skip
    ys = np.array([getattr(p, y) for p in points], dtype=np.float64)
    xs = np.array([p.fit_time_s for p in points], dtype=np.float64)
    ok = np.isfinite(xs) & np.isfinite(ys) & (xs > 0) & (ys > 0)
    for sweep_name, marker in SWEEP_MARKERS.items():
        sel = ok & np.array([p.sweep == sweep_name for p in points])
        if sel.any():
            ax.scatter(xs[sel], ys[sel], marker=marker, s=60 if marker == "*" else 30,
                       label=sweep_name, zorder=3)  # fmt: skip
    on = ok & np.array([bool(getattr(p, front)) for p in points])
    if on.any():
        order = np.argsort(xs[on])
        fx, fy = xs[on][order], ys[on][order]
        ax.step(fx, fy, where="post", color="black", linewidth=1.2, zorder=2,
                label="Pareto front")  # fmt: skip
        ax.scatter(fx, fy, s=140, facecolors="none", edgecolors="black", linewidths=1.4,
                   zorder=4)  # fmt: skip
    if annotate:
        for p, xv, yv, good in zip(points, xs, ys, ok, strict=True):
            if good and getattr(p, front):
                ax.annotate(p.label, (xv, yv), textcoords="offset points", xytext=(5, 4),
                            fontsize=7)  # fmt: skip
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("fit wall time, steady state (s)")
    ax.set_ylabel({"full_loss": "loss on the full table", "render_rmse": "render RMSE"}.get(y, y))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return ax


def write_tradeoff(points: Sequence[TradeoffPoint], out_dir, *, title: str = "") -> dict:
    """Write tradeoff.csv, tradeoff.md and tradeoff.png (two panels: full-table loss and
    render RMSE against fit time) into `out_dir` atomically; returns name -> path."""
    from matplotlib.figure import Figure

    out = prepare_output_dir(out_dir)
    paths = {"csv": out / "tradeoff.csv", "md": out / "tradeoff.md", "png": out / "tradeoff.png"}
    write_text_atomic(paths["csv"], tradeoff_csv(points))
    heading = f"# Speed against accuracy{': ' + title if title else ''}\n\n"
    write_text_atomic(paths["md"], heading + tradeoff_markdown(points))
    fig = Figure(figsize=(11, 4.6), layout="constrained")
    ax_loss, ax_render = fig.subplots(1, 2)
    plot_pareto(ax_loss, points, y="full_loss", front="pareto_loss")
    plot_pareto(ax_render, points, y="render_rmse", front="pareto_render")
    ax_loss.set_title("fit time vs loss on the full table", fontsize=9)
    ax_render.set_title("fit time vs in-scene render error", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    write_figure_png(fig, paths["png"], dpi=110)
    return paths
