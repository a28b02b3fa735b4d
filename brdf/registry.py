"""The one registry of analytic models: name -> `BRDFModel`, cheapest first.

It drives the CLI choices, the test parametrisation and the Mitsuba plugin registration.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from . import (
    blinn_phong,
    ggx,
    ggx_f82,
    ggx_two_lobe,
    gltf,
    gltf_clearcoat,
    lambert,
    phong,
    torrance_sparrow,
)
from ._model import BRDFModel
from .errors import UnknownNameError

MODELS: Mapping[str, BRDFModel] = MappingProxyType(
    {
        m.MODEL.name: m.MODEL
        for m in (
            lambert,
            phong,
            blinn_phong,
            torrance_sparrow,
            ggx,
            ggx_f82,
            gltf,
            gltf_clearcoat,
            ggx_two_lobe,
        )
    }
)
"""Registered models in order of evaluation cost (lambert < phong < blinn-phong <
torrance-sparrow < ggx < gltf < gltf-clearcoat < ggx-two-lobe), with ggx-f82, ggx's variant
with the F82-tint Fresnel, beside ggx (its shader costs 103 SPIR-V instructions, gltf's 101:
`studies.shader_cost`)."""

DEFAULT_MODELS: tuple[str, ...] = ("lambert", "blinn-phong", "torrance-sparrow", "ggx", "gltf")
"""The models fitted, reported and tried by model selection when none are named: the
classics that fixed-function and older pipelines draw (Phong's mirror lobe is Blinn-Phong's
family) and the two GGX models engines draw. The others are asked for by name."""


def get_model(name: str | BRDFModel) -> BRDFModel:
    """The model called `name` (a `BRDFModel` is returned as is)."""
    if isinstance(name, BRDFModel):
        return name
    try:
        return MODELS[name]
    except KeyError:
        raise UnknownNameError(
            f"unknown model {name!r} (choose from {', '.join(MODELS)})"
        ) from None


def parse_model_list(text: str) -> tuple[BRDFModel, ...]:
    """Models from a comma-separated list such as 'phong,blinn-phong'."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise UnknownNameError(f"no model named in {text!r} (choose from {', '.join(MODELS)})")
    return tuple(get_model(n) for n in names)
