"""Fitted-looking parameters of every model, shared by the export, shader and raster tests."""

from brdf import MODELS

FITTED = {
    "lambert": {"kd": [0.4, 0.3, 0.2]},
    "phong": {"kd": [0.2, 0.1, 0.05], "ks": [0.6, 0.5, 0.3], "exponent": 120.0},
    "blinn-phong": {"kd": [0.24, 0.16, 0.05], "ks": [1.17, 0.81, 0.32], "exponent": 96.5},
    "torrance-sparrow": {
        "kd": [0.25, 0.16, 0.03],
        "ks": [0.62, 0.43, 0.19],
        "roughness": 0.143,
        "f0": 1.0,
    },
}


def fitted(name: str) -> dict:
    """A fitted-looking parameter set of `name` (a model added later: its defaults)."""
    model = MODELS[name]
    return FITTED.get(name) or {k: v.tolist() for k, v in model.default_params().items()}
