"""Texels per second of the per-texel fit, for `brdf-fit bench`.

`run_texel_bench(size, lights)` synthesises what `brdf-fit capture` gives a fit at one pixel
per texel, without rendering: the built-in ``tile-mosaic`` (gltf maps) on the planar sample,
the camera and the ``dome`` lights of `scenes.svbrdf.light_stage`, and per texel and light
one sample at the texel's centre (y = f_r cos(theta_i) of the truth, a = I / d^2). It fits
every texel with `fitting.texel_tiles.fit_texels` twice: the first call pays the compilation
(``first_call_s``), the second is the steady state (``time_s``; `texels_per_s` = texels /
time_s). Both use the devices JAX sees. ``cpu_s`` is this process's CPU time during the
steady call (on a loaded machine, the better measure); ``max_error`` the largest absolute
error of any texel's parameter against the truth.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass

import numpy as np

from brdf.checks import check_integer
from brdf.registry import get_model

BENCH_MATERIAL = "tile-mosaic"
INTENSITY = 50.0


@dataclass(frozen=True)
class TexelBenchRecord:
    """One timed per-texel fit (see the module docstring)."""

    model: str
    size: int
    lights: int
    samples: int
    first_call_s: float
    time_s: float
    cpu_s: float
    devices: int
    converged: int
    max_error: float

    @property
    def texels_per_s(self) -> float:
        return self.size * self.size / self.time_s if self.time_s > 0 else float("inf")

    def to_record(self) -> dict:
        return {**asdict(self), "texels_per_s": self.texels_per_s}


def texel_bench_samples(size: int, lights: int):
    """(texel, wi, wo, y, a, truth maps) of the synthetic capture (module docstring)."""
    import jax
    import jax.numpy as jnp

    from scenes.svbrdf.light_stage import CAMERA_DISTANCE, light_positions
    from scenes.svbrdf.textures import material_maps, texel_grid

    maps = material_maps(BENCH_MATERIAL, size)
    u, v = texel_grid(size)
    points = np.stack([2 * u - 1, 2 * v - 1, np.zeros_like(u)], -1).reshape(-1, 1, 3)
    to_light = light_positions("dome", lights)[None] - points
    d2 = np.sum(to_light**2, -1)
    wi = to_light / np.sqrt(d2)[..., None]
    wo = np.array([0.0, 0.0, CAMERA_DISTANCE]) - points
    wo = np.broadcast_to(wo / np.linalg.norm(wo, axis=-1, keepdims=True), wi.shape)
    model = get_model(maps.model)
    params = {k: x.reshape(-1, x.shape[-1]) for k, x in maps.params.items()}
    per = {p.name: params[p.name] if p.colour else params[p.name][:, 0] for p in model.parameters}
    with jax.enable_x64(True):
        f = jax.vmap(model.eval)(
            {k: jnp.asarray(x) for k, x in per.items()}, jnp.asarray(wi), jnp.asarray(wo)
        )
    y = np.asarray(f) * wi[..., 2:3]
    texel = np.repeat(np.arange(size * size), lights)
    a = INTENSITY / d2.reshape(-1)
    return texel, wi.reshape(-1, 3), wo.reshape(-1, 3), y.reshape(-1, 3), a, params


def run_texel_bench(size: int = 64, lights: int = 16, *, model: str = "gltf",
                    options=None) -> TexelBenchRecord:  # fmt: skip
    """Time the per-texel fit of a synthetic size x size capture (module docstring);
    `options` the `fitting.texels.TexelOptions` (None: the defaults)."""
    import jax

    from fitting.texel_tiles import fit_texels

    check_integer("texel bench size", size, 4, 4096)
    check_integer("texel bench lights", lights, 1, 256)
    texel, wi, wo, y, a, truth = texel_bench_samples(size, lights)
    start = time.perf_counter()
    fit_texels(model, texel, wi, wo, y, a, size, options)
    first = time.perf_counter() - start
    cpu, start = os.times(), time.perf_counter()
    maps = fit_texels(model, texel, wi, wo, y, a, size, options)
    elapsed = time.perf_counter() - start
    after = os.times()
    error = max(float(np.nanmax(np.abs(maps.params[k] - truth[k]))) for k in truth)
    return TexelBenchRecord(
        get_model(model).name, int(size), int(lights), int(texel.size), first, elapsed,
        (after.user + after.system) - (cpu.user + cpu.system), len(jax.devices()),
        maps.status_counts()["converged"], error,
    )  # fmt: skip


def texel_line(record: TexelBenchRecord) -> str:
    """One line for the bench's output."""
    return (
        f"per-texel fit ({record.model}, {record.size}x{record.size} texels, {record.lights} "
        f"lights, {record.devices} devices): {record.texels_per_s:.0f} texels/s "
        f"(steady {record.time_s:.2f} s wall, {record.cpu_s:.2f} s CPU; first call "
        f"{record.first_call_s:.2f} s); {record.converged} converged, largest parameter error "
        f"{record.max_error:.2g}\n"
    )
