"""Mitsuba 3's own inverse rendering of a capture's textures, for comparison with
`brdf-fit fit-svbrdf`: Adam on the bitmap data of the textured BSDF, as in Mitsuba's
tutorials (``params[key]``, ``mi.ad.Adam``, render, ``dr.backward``, ``opt.step()``,
``params.update(opt)``).

The scene is the capture's (``light_00.xml``: camera, sample), its BSDF the toolkit's
textured plugin of the material's model (the model the capture was rendered with, so the
optimum is the truth), its maps starting from constants (base colour 0.5, every grey map
0.5); the integrator ``prb`` with max_depth 2 (direct light: what the capture's ``direct``
integrator renders). Each iteration renders the sample under every fit light (the point
light's position set from capture.json) at --spp, adds the images' mean squared errors,
back-propagates, steps Adam and clamps the maps to [0, 1] (roughness to [0.01, 1]). After
each iteration the maps' RMSE against ``truth/`` (as `studies.svbrdf_truth.map_errors`
measures the fit's: over texels and channels, per map) is recorded, and the run stops when
the largest map RMSE is at or below --target or after --max-seconds.

Usage (the capture from `brdf-fit capture MATERIAL --out-dir D`):

    .venv/bin/python scripts/svbrdf_adam.py D --target 0.01 --max-seconds 600 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("capture")
    parser.add_argument("--target", type=float, default=0.01)
    parser.add_argument("--max-seconds", type=float, default=600.0)
    parser.add_argument("--lr", type=float, default=0.02)
    parser.add_argument("--spp", type=int, default=4)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)

    import drjit as dr

    from brdf.registry import get_model
    from export.mitsuba_textures import textured_plugin_xml
    from scenes.images import read_exr, write_exr
    from scenes.mitsuba.loader import load_mitsuba
    from scenes.svbrdf import register_svbrdf_plugins
    from scenes.svbrdf.relight import scene_with_maps

    mi = load_mitsuba()
    register_svbrdf_plugins()
    capture = Path(args.capture)
    record = json.loads((capture / "capture.json").read_text())
    model = get_model(record["model"])
    size = int(record["texture_size"])
    truth = {p.name: np.asarray(read_exr(capture / "truth" / f"{p.name}.exr"), np.float64)
             for p in model.parameters}  # fmt: skip
    start_dir = Path(tempfile.mkdtemp(prefix="svbrdf-adam-"))  # the constant start maps
    files = {}
    for p in model.parameters:
        files[p.name] = str(start_dir / f"{p.name}.exr")
        write_exr(files[p.name], np.full((size, size, 3), 0.5, np.float32))
    text = scene_with_maps(capture / "light_00.xml", textured_plugin_xml(model.name, files))
    text = re.sub(r'<integrator type="direct">.*?</integrator>',
                  '<integrator type="prb"><integer name="max_depth" value="2"/>'
                  '<boolean name="hide_emitters" value="true"/></integrator>', text, flags=re.S)  # fmt: skip
    scene = mi.load_string(text)
    params = mi.traverse(scene)
    keys = {p.name: f"sample.bsdf.{p.name}.data" for p in model.parameters}
    references = [mi.TensorXf(np.asarray(read_exr(capture / f"light_{k:02d}.exr"), np.float32))
                  for k in range(len(record["lights"]))]  # fmt: skip
    opt = mi.ad.Adam(lr=args.lr)
    for key in keys.values():
        opt[key] = params[key]
    params.update(opt)
    history, t0 = [], time.perf_counter()
    cpu0 = os.times()
    while True:
        loss_total = 0.0
        for k, position in enumerate(record["lights"]):
            params["light_00.position"] = mi.Point3f(*position)
            params.update()
            image = mi.render(scene, params, spp=args.spp, seed=len(history) * 100 + k)
            loss = dr.mean(dr.square(image - references[k]), axis=None)
            dr.backward(loss)
            loss_total += float(loss.array[0]) if hasattr(loss, "array") else float(loss[0])
        opt.step()
        for name, key in keys.items():
            low = 0.01 if name.endswith("roughness") else 0.0
            opt[key] = dr.clip(opt[key], low, 1.0)
        params.update(opt)
        errors = {}
        for p in model.parameters:
            width = 3 if p.colour else 1
            fitted = np.asarray(params[keys[p.name]], np.float64).reshape(size, size, -1)
            diff = fitted[..., :width] - truth[p.name][..., :width]
            errors[p.name] = float(np.sqrt(np.mean(diff**2)))
        elapsed = time.perf_counter() - t0
        cpu = os.times()
        history.append({"iteration": len(history) + 1, "time_s": elapsed, "loss": loss_total,
                        "cpu_s": (cpu.user + cpu.system) - (cpu0.user + cpu0.system),
                        "rmse": errors})  # fmt: skip
        worst = max(errors.values())
        if len(history) % 10 == 1:
            print(f"iteration {len(history)}  {elapsed:.1f} s  loss {loss_total:.4g}  "
                  f"largest map RMSE {worst:.4g}", flush=True)  # fmt: skip
        if worst <= args.target or elapsed >= args.max_seconds:
            break
    out = {"capture": str(capture), "model": model.name, "lights": len(record["lights"]),
           "texture_size": size, "spp": args.spp, "lr": args.lr, "target": args.target,
           "reached": worst <= args.target, "iterations": len(history),
           "time_s": history[-1]["time_s"], "cpu_s": history[-1]["cpu_s"],
           "final_rmse": history[-1]["rmse"], "history": history,
           "load": os.getloadavg()}  # fmt: skip
    print(f"{'reached' if out['reached'] else 'stopped at'} largest map RMSE {worst:.4g} after "
          f"{len(history)} iterations, {out['time_s']:.1f} s wall, {out['cpu_s']:.1f} s CPU")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
