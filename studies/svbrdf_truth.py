"""A spatially varying fit's maps against a capture's ground truth (``D/truth/``).

`map_errors(maps_dir, model, truth_dir)` compares the maps a fit wrote (the exported ones,
``maps/<model>.<param>.exr``, undetermined texels filled from their neighbours) with
``truth/<param>.exr`` of `brdf-fit capture`, texel by texel, where the fit's model is the
truth's (the material's own model) and the sizes agree: per parameter the RMSE over texels
and channels, the largest absolute error and the share of texels within 0.01 (parameters are
in [0, 1]), over the texels where the truth uses the parameter (`USED_WHERE`: the coat's
roughness only under a coat); with a normal map on both sides, the angle between the fitted and the true
normal (degrees: mean, median, 95th percentile, largest). None where they cannot be
compared (another model, another size, no truth).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from brdf.registry import get_model

from .svbrdf_outputs import read_maps

USED_WHERE = {"clearcoat_roughness": "clearcoat"}
"""A parameter the images see only where another one (in the truth) is above 0."""


def _truth(truth_dir: Path, model: str, size: tuple[int, int]):
    from scenes.images import read_exr

    files = {p.name: truth_dir / f"{p.name}.exr" for p in get_model(model).parameters}
    if not all(f.is_file() for f in files.values()):
        return None
    truth = {k: np.asarray(read_exr(f), np.float64) for k, f in files.items()}
    if any(t.shape[:2] != size for t in truth.values()):
        return None
    normal = truth_dir / "normal.exr"
    n = None
    if normal.is_file():
        n = 2.0 * np.asarray(read_exr(normal), np.float64) - 1.0
        n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    return truth, n


def map_errors(maps_dir, model: str, truth_dir, truth_model: str | None = None) -> dict | None:
    """The errors of one model's maps against the truth (module docstring)."""
    name = get_model(model).name
    if truth_model is not None and get_model(truth_model).name != name:
        return None
    fitted, normal = read_maps(maps_dir, name)
    size = next(iter(fitted.values())).shape[:2]
    found = _truth(Path(truth_dir), name, size)
    if found is None:
        return None
    truth, true_normal = found
    out = {}
    for p in get_model(name).parameters:
        width = 3 if p.colour else 1
        used = np.ones(size, bool)
        if p.name in USED_WHERE:
            used = truth[USED_WHERE[p.name]][..., 0] > 0
        if not np.any(used):
            continue
        diff = (fitted[p.name][..., :width] - truth[p.name][..., :width])[used]
        per_texel = np.max(np.abs(diff), axis=-1)
        out[p.name] = {"rmse": float(np.sqrt(np.mean(diff**2))), "max": float(per_texel.max()),
                       "within_0.01": float(np.mean(per_texel <= 0.01)),
                       "texels": int(np.count_nonzero(used))}  # fmt: skip
    if normal is not None and true_normal is not None:
        cos = np.clip(np.sum(normal * true_normal, axis=-1), -1.0, 1.0)
        angle = np.degrees(np.arccos(cos)).reshape(-1)
        out["normal_deg"] = {"mean": float(angle.mean()), "median": float(np.median(angle)),
                             "p95": float(np.percentile(angle, 95)), "max": float(angle.max())}  # fmt: skip
    return out
