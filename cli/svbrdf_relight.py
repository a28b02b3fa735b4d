"""`brdf-fit render` and `raster` of a spatially varying fit (``--fit OUT/svbrdf.json``):
its maps under the held-out lights of the capture, beside the photographs."""

from __future__ import annotations

import argparse


def is_svbrdf_fit(path: str) -> bool:
    """Whether `--fit` names a fit-svbrdf record (``svbrdf.json``)."""
    from pathlib import Path

    return Path(path).name.endswith("svbrdf.json")


def run_relight(args: argparse.Namespace, capture: str, models, method: str) -> int:
    """Check, draw, print one line per image; exit code."""
    from brdf.outputs import check_output_dir
    from studies.svbrdf_relight import fit_models, held_out_pairs, relight_svbrdf

    check_output_dir(args.out_dir)
    fit_models(args.fit, models)
    held_out_pairs(capture)
    result = relight_svbrdf(args.fit, capture, args.out_dir, models=models, method=method,
                            supersample=getattr(args, "supersample", 4))  # fmt: skip
    if not getattr(args, "quiet", False):
        for r in result.rows:
            psnr = "inf" if r["psnr"] is None else f"{r['psnr']:.2f}"
            print(f"{r['light']:<14} {r['model']:<16} {method}  PSNR {psnr} dB  "
                  f"RMSE {r['rmse']:.4g}  {r['time_s']:.2f} s")  # fmt: skip
        for model, s in result.summary.items():
            print(f"{model:<16} held-out mean PSNR {s['mean_psnr']:.2f} dB, "
                  f"lowest {s['min_psnr']:.2f} dB over {s['lights']} lights")  # fmt: skip
        for model, errors in result.truth.items():
            maps = ", ".join(f"{k} {v['rmse']:.3g}" for k, v in errors.items() if "rmse" in v)
            line = f"{model:<16} maps against the truth: RMSE {maps}"
            if "normal_deg" in errors:
                n = errors["normal_deg"]
                line += f"; normals median {n['median']:.3g} deg, p95 {n['p95']:.3g}, max {n['max']:.3g}"
            print(line)
        print(f"wrote {len(result.paths)} files under {args.out_dir}")
    return 0
