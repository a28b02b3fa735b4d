"""Parameters shared by several models."""

from ._model import Parameter, albedo_parameter

KD = albedo_parameter("kd", "diffuse albedo, RGB, dimensionless", default=0.5)
KS = albedo_parameter("ks", "specular albedo, RGB, dimensionless", default=0.3)
EXPONENT = Parameter(
    "exponent", False, 1.0, 1e6, "specular exponent n (lobe sharpness), dimensionless", default=50.0
)
