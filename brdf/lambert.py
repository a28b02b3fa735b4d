"""Lambert: f_r = kd / pi."""

from __future__ import annotations

from ._geometry import mask_horizon
from ._lazy import jnp
from ._model import BRDFModel, Params
from .shared import KD


def diffuse_term(kd: jnp.ndarray, wi: jnp.ndarray) -> jnp.ndarray:
    """kd / pi broadcast to the batch of `wi`, shape (..., 3); no horizon mask."""
    return jnp.broadcast_to(kd / jnp.pi, wi.shape[:-1] + (3,)).astype(wi.dtype)


def evaluate(params: Params, wi: jnp.ndarray, wo: jnp.ndarray) -> jnp.ndarray:
    return mask_horizon(diffuse_term(params["kd"], wi), wi, wo)


MODEL = BRDFModel(
    name="lambert",
    formula="f_r = kd / pi",
    parameters=(KD,),
    eval_fn=evaluate,
    energy_note="directional albedo = kd; energy-conserving for kd <= 1",
    specular_albedo_bound=0.0,
)
