"""Fitting metrics and the error measures reported with every fit.

All metrics act on per-sample quantities of the fitted samples only (missing samples and
samples beyond the grazing cut-off never enter). With y the measured and f the fitted f_r
(1/sr, per RGB channel), c = cos(theta_i), and w the sample weight (the sample's
direction-pair measure, times the user's extra weights), each metric is a residual vector r
whose loss is   loss = sum_{samples, channels} r^2 / (3 * sum w)   (a weighted mean square):

- "ngan"  (Ngan, Durand, Matusik 2005): r = sqrt(w) * (y - f) * c
- "log"   (Löw et al. 2012, E2):        r = sqrt(w) * (log(1 + y c) - log(1 + f c)).
          Löw's sin(theta_i) factor is the solid-angle Jacobian of a uniform angular grid;
          here the weight w is already the sample's solid-angle measure, so it replaces
          sin(theta_i) (multiplying both in would count the measure twice).
- "cbrt"  (cube-root compression, Forés et al. 2012):
                                        r = sqrt(w) * (cbrt(y c + eps) - cbrt(f c + eps)),
          eps = 1e-6 keeps the derivative finite where f c = 0.

Error measures (same for every metric), with d = (y - f) c over the fitted samples:
  rmse = sqrt(sum w d^2 / (3 sum w)),  relative_error = sqrt(sum w d^2 / sum w (y c)^2)
(relative_error is 0 when both sums are 0, i.e. black data fitted exactly).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from brdf.errors import UnknownNameError

if TYPE_CHECKING:
    import jax.numpy as jnp

METRICS: tuple[str, ...] = ("ngan", "log", "cbrt")
CBRT_EPS = 1e-6
DEFAULT_GRAZING_CUTOFF_DEG = 80.0


def check_metric(name: str) -> str:
    if name not in METRICS:
        raise UnknownNameError(f"unknown metric {name!r} (choose from {', '.join(METRICS)})")
    return name


def is_linear(metric: str) -> bool:
    """True when the residual is linear in f (so kd, ks can be solved in closed form)."""
    return metric == "ngan"


def metric_residual(
    metric: str, measured: jnp.ndarray, fitted: jnp.ndarray, cos_i: jnp.ndarray, root_w: jnp.ndarray
) -> jnp.ndarray:
    """Residual (3, N) of `metric` for channel-major `measured` and `fitted` (3, N);
    `root_w` (N,) is sqrt(w) / sqrt(3 sum w) (0 on padding)."""
    target = metric_target(metric, measured, cos_i)
    return residual_from_target(metric, target, fitted, cos_i, root_w)


def metric_target(metric: str, measured: jnp.ndarray, cos_i: jnp.ndarray) -> jnp.ndarray:
    """The measured side (3, N) of `metric`'s residual, which depends on no fit: computed
    once where many fits of the same data are scored (see `residual_from_target`)."""
    import jax.numpy as jnp

    if metric == "ngan":
        return measured
    if metric == "log":
        return jnp.log1p(jnp.maximum(measured * cos_i, 0.0))
    if metric == "cbrt":
        return cube_root(measured * cos_i + CBRT_EPS)
    raise UnknownNameError(f"unknown metric {metric!r} (choose from {', '.join(METRICS)})")


def cube_root(x: jnp.ndarray) -> jnp.ndarray:
    """The real cube root, to about 1e-15 relative for |x| > 1e-280: exp(log|x| / 3) and one
    Newton step, with the sign of x (0 at 0). XLA's own `cbrt`, or a `where` in the
    expression, makes the CPU loop scalar: 60 against 12 ms for 2.7 million float64 values."""
    import jax.numpy as jnp

    size = jnp.abs(x)
    y = jnp.exp(jnp.log(size + 1e-300) / 3.0)
    y = y - (y - size / (y * y)) / 3.0
    return jnp.sign(x) * y


def residual_from_target(
    metric: str, target: jnp.ndarray, fitted: jnp.ndarray, cos_i: jnp.ndarray, root_w: jnp.ndarray
) -> jnp.ndarray:
    """`metric_residual` from the measured side `metric_target` gives (the same arithmetic)."""
    import jax.numpy as jnp

    if metric == "ngan":
        return root_w * (target - fitted) * cos_i
    if metric == "log":
        return root_w * (target - jnp.log1p(fitted * cos_i))
    if metric == "cbrt":
        return root_w * (target - cube_root(fitted * cos_i + CBRT_EPS))
    raise UnknownNameError(f"unknown metric {metric!r} (choose from {', '.join(METRICS)})")


def error_measures(
    measured: jnp.ndarray, fitted: jnp.ndarray, cos_i: jnp.ndarray, weight: jnp.ndarray
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(rmse, relative_error) of f_r cos(theta_i), channel-major (3, N) values; `weight` (N,)
    is w (0 on padding)."""
    import jax.numpy as jnp

    c = cos_i
    w = weight
    diff2 = jnp.sum(w * ((measured - fitted) * c) ** 2)
    ref2 = jnp.sum(w * (measured * c) ** 2)
    rmse = jnp.sqrt(diff2 / (3.0 * jnp.sum(weight)))
    relative = jnp.where(diff2 > 0, jnp.sqrt(diff2 / jnp.where(ref2 > 0, ref2, 1.0)), 0.0)
    relative = jnp.where((ref2 > 0) | (diff2 == 0), relative, jnp.inf)
    return rmse, relative
