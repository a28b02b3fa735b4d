"""Warm fit times per model on one catalog material's full MERL grid, in one process.

    .venv/bin/python scripts/fit_times.py [MATERIAL] [MODEL,MODEL...]

Each model is fitted three times (`fitting.fit`, its defaults); the first call pays the
compilation, and the faster of the other two is reported as wall time
(`time.perf_counter`) and CPU time (`time.process_time`, every thread of the process), with
the machine's load average. One JSON line per model, keys sorted.
"""

from __future__ import annotations

import json
import os
import sys
import time

DEFAULT_MODELS = "ggx,ggx-f82,gltf,gltf-clearcoat,ggx-two-lobe"


def main(argv: list[str]) -> int:
    from fitting import fit
    from scenes.sources import load_table

    material = argv[0] if argv else "gold-metallic-paint"
    table = load_table(material)
    for model in (argv[1] if len(argv) > 1 else DEFAULT_MODELS).split(","):
        runs = []
        for _ in range(3):
            wall, cpu = time.perf_counter(), time.process_time()
            result = fit(model, table)
            runs.append((time.perf_counter() - wall, time.process_time() - cpu))
        warm = min(runs[1:])
        record = {"cpu_s": round(warm[1], 3), "first_call_s": round(runs[0][0], 2),
                  "iterations": result.iterations, "load": round(os.getloadavg()[0], 1),
                  "loss": result.loss, "material": material, "model": model,
                  "wall_s": round(warm[0], 3)}  # fmt: skip
        print(json.dumps(record, sort_keys=True), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
