"""Mitsuba 3 BSDF plugins of the analytic models (one per registry entry) and of MERL tables.

Plugin names: ``brdf_<model>`` with ``-`` replaced by ``_`` (``brdf_lambert``, ``brdf_phong``,
``brdf_blinn_phong``, ``brdf_torrance_sparrow``) and ``merl_table``. They exist only after
`register_plugins()` (explicit, idempotent; `render` calls it).

Conventions. Mitsuba's ``si.wi`` points to the camera (the previous path vertex) and its
``wo`` argument to the light, so ``eval`` computes the model's f_r(wi = Mitsuba's ``wo``,
wo = ``si.wi``) * cos(theta of Mitsuba's ``wo``), 0 when either direction is at or below the
horizon (one-sided, front side only). That is the physical assignment, the one the virtual
gonioreflectometer (`scenes.mitsuba.gonio`) inverts; it matters for `gltf-clearcoat`, whose coat
Fresnel reads the view direction only (the other models are reciprocal). Sampling draws
Mitsuba's ``wo`` given ``si.wi``; lobes reflect ``si.wi`` about a sampled half vector.

Sampling: with probability ``p_lobe = a_s / (a_d + a_s)`` the specular lobe is sampled,
otherwise the cosine hemisphere. ``a_d = mean(kd)``; ``a_s = mean(ks)`` for Phong and
Blinn-Phong and ``mean(ks) * (f0 + (1 - f0) / 21)`` for Torrance-Sparrow (the cosine-weighted
hemispherical mean of Schlick's F). Lobes: Phong, cos^n about the mirror direction,
pdf (n+1)/(2 pi) cos^n; Blinn-Phong, half vector with pdf_h (n+1)/(2 pi) (n.h)^n; Beckmann,
half vector with pdf_h D(h) (n.h) (GGX the same, `scenes.mitsuba.microfacet_twins`); a half-vector
pdf maps to wo by 1 / (4 wo.h). ``pdf`` is
the same mixture density, so ``sample`` and ``pdf`` agree exactly.

The plugin classes are defined inside `_plugin_classes` (one long function) because their base
class, `mi.BSDF`, exists only once Mitsuba is loaded.

The tabulated plugin looks up the nearest MERL bin (reference reader's index math, in Dr.Jit
float32); missing (NaN or negative) cells render as 0; it samples the cosine hemisphere.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from brdf.errors import DataFormatError, InvalidParameterError
from brdf.merl import MERL_SHAPE
from brdf.registry import MODELS, get_model

from . import classic_twins as twins
from . import microfacet_twins as ggx_twins
from .loader import load_mitsuba

TABLE_PLUGIN = "merl_table"


def plugin_name(model_name: str) -> str:
    """Mitsuba plugin name of a registry model: ``brdf_<name>`` with ``-`` -> ``_``."""
    return "brdf_" + get_model(model_name).name.replace("-", "_")


FLOAT32_MAX = float(np.finfo(np.float32).max)


def model_bsdf_dict(model_name: str, params: Mapping[str, object]) -> dict:
    """Mitsuba BSDF dict of `model_name` with `params` (validated; RGB as lists of 3 floats).

    A value beyond float32's range (Mitsuba's CPU variant renders in float32) is refused."""
    model = get_model(model_name)
    checked = model.validate(params)
    bsdf: dict = {"type": plugin_name(model.name)}
    for p in model.parameters:
        value = checked[p.name]
        if np.any(np.abs(value) > FLOAT32_MAX):
            raise InvalidParameterError(
                f"model {model.name!r}: {p.name}={np.asarray(value).tolist()} is beyond "
                f"float32's range ({FLOAT32_MAX:.4g}), the precision Mitsuba renders in"
            )
        bsdf[p.name] = [float(v) for v in value] if p.colour else float(value)
    return bsdf


def table_bsdf_dict(table) -> dict:
    """Mitsuba BSDF dict rendering a MERL table (a `MERLTable` or its (90, 90, 180, 3) values).

    NaN (missing) and negative cells become 0; values are stored as float32.
    """
    values = np.asarray(getattr(table, "values", table), dtype=np.float64)
    if values.shape != (*MERL_SHAPE, 3):
        raise DataFormatError(
            f"MERL table values must have shape (90, 90, 180, 3), got {values.shape}"
        )
    if np.isinf(values).any():
        raise DataFormatError("MERL table has infinite values")
    clean = np.where(np.isnan(values) | (values < 0), 0.0, values).astype(np.float32)
    mi = load_mitsuba()
    return {"type": TABLE_PLUGIN, "values": mi.TensorXf(clean.reshape(-1, 3))}


def property_value(model_name: str, name: str, value, colour: bool):
    """A plugin parameter from Mitsuba's property: for an RGB parameter a number (every
    channel, as Mitsuba's own plugins take it), three numbers or an ``rgb`` colour; for a
    scalar one a number. `InvalidParameterError` naming the plugin and parameter otherwise
    (Mitsuba reports it after "failed to instantiate")."""
    plugin = plugin_name(model_name)
    if isinstance(value, bool) or isinstance(value, str):
        raise InvalidParameterError(f"{plugin}: {name} must be a number, got {value!r}")
    if isinstance(value, int | float):
        return [float(value)] * 3 if colour else float(value)
    try:
        values = [float(v) for v in value]
    except (TypeError, ValueError):
        kind = type(value).__name__
        raise InvalidParameterError(
            f"{plugin}: {name} must be {'a number or an RGB colour' if colour else 'a number'} "
            f"(a constant: the plugin takes no texture), got a {kind}"
        ) from None
    if not colour or len(values) != 3:
        raise InvalidParameterError(
            f"{plugin}: {name} must be {'one or three numbers' if colour else 'a number'}, "
            f"got {len(values)} numbers"
        )
    return values


@dataclass(frozen=True)
class DrJitTwin:
    """The Dr.Jit version of a registry model: f_r and (for specular models) its lobe sampler."""

    f_r: Callable
    lobe_sample: Callable | None = None
    lobe_pdf: Callable | None = None
    lobe_albedo: Callable | None = None
    diffuse_albedo: Callable | None = None
    """Mean diffuse albedo for the sampling mixture (default: mean(kd))."""


TWINS: Mapping[str, DrJitTwin] = {
    "lambert": DrJitTwin(twins.diffuse),
    "phong": DrJitTwin(twins.phong, twins.phong_sample, twins.phong_pdf, twins.albedo_ks),
    "blinn-phong": DrJitTwin(
        twins.blinn_phong, twins.blinn_phong_sample, twins.blinn_phong_pdf, twins.albedo_ks
    ),
    "torrance-sparrow": DrJitTwin(
        twins.torrance_sparrow,
        twins.beckmann_sample,
        twins.beckmann_pdf,
        twins.albedo_ks_schlick,
    ),
    "ggx": DrJitTwin(
        ggx_twins.ggx_f_r, ggx_twins.ggx_sample, ggx_twins.ggx_pdf, ggx_twins.ggx_albedo
    ),
    "ggx-f82": DrJitTwin(
        ggx_twins.ggx_f82_f_r, ggx_twins.ggx_sample, ggx_twins.ggx_pdf, ggx_twins.ggx_f82_albedo
    ),
    "gltf": DrJitTwin(
        ggx_twins.gltf_f_r,
        ggx_twins.gltf_sample,
        ggx_twins.gltf_pdf,
        ggx_twins.gltf_albedo,
        ggx_twins.gltf_diffuse_albedo,
    ),
    "gltf-clearcoat": DrJitTwin(
        ggx_twins.clearcoat_f_r,
        ggx_twins.clearcoat_sample,
        ggx_twins.clearcoat_pdf,
        ggx_twins.clearcoat_albedo,
        ggx_twins.clearcoat_diffuse_albedo,
    ),
    "ggx-two-lobe": DrJitTwin(
        ggx_twins.two_lobe_f_r,
        ggx_twins.two_lobe_sample,
        ggx_twins.two_lobe_pdf,
        ggx_twins.two_lobe_albedo,
    ),
}
"""Registry model name -> Dr.Jit twin. `register_plugins` fails on a model missing here."""


# --- Plugin classes (built once Mitsuba is loaded) -------------------------------------------


@functools.cache
def _plugin_classes():
    mi = load_mitsuba()
    import drjit as dr

    diffuse_flag = mi.BSDFFlags.DiffuseReflection
    glossy_flag = mi.BSDFFlags.GlossyReflection
    front = mi.BSDFFlags.FrontSide

    class PluginBSDF(mi.BSDF):
        """Shared plumbing: subclasses define `eval_pdf`; `eval`, `pdf` and the sample record
        follow from it."""

        def eval(self, ctx, si, wo, active=True):
            return self.eval_pdf(ctx, si, wo, active)[0]

        def pdf(self, ctx, si, wo, active=True):
            return self.eval_pdf(ctx, si, wo, active)[1]

        def sampled(self, ctx, si, wo, lobe_chosen, active):
            """(BSDFSample3f, weight = f_r cos / pdf) for a direction `wo` already drawn."""
            value, pdf = self.eval_pdf(ctx, si, wo, active)
            ok = active & (pdf > 0)
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = wo
            bs.pdf = dr.select(ok, pdf, 0.0)
            bs.eta = 1.0
            bs.sampled_type = dr.select(
                lobe_chosen, mi.UInt32(+glossy_flag), mi.UInt32(+diffuse_flag)
            )
            bs.sampled_component = dr.select(lobe_chosen, mi.UInt32(1), mi.UInt32(0))
            return bs, dr.select(ok, value / dr.select(ok, pdf, 1.0), 0.0)

    class AnalyticBSDF(PluginBSDF):
        """A registry model as a Mitsuba BSDF (see the module docstring for conventions)."""

        def __init__(self, props, model_name):
            mi.BSDF.__init__(self, props)
            self.model = get_model(model_name)
            self.twin = TWINS[model_name]
            raw = {}
            for p in self.model.parameters:
                if p.name not in props:
                    raw[p.name] = self.model.default_params()[p.name]
                else:
                    raw[p.name] = property_value(model_name, p.name, props[p.name], p.colour)
            checked = self.model.validate(raw)
            self.params = {
                p.name: mi.Color3f(*(float(v) for v in checked[p.name]))
                if p.colour
                else mi.Float(float(checked[p.name]))
                for p in self.model.parameters
            }
            flags = diffuse_flag | front
            self.m_components = [diffuse_flag | front]
            if self.twin.lobe_sample is not None:
                flags = flags | glossy_flag
                self.m_components.append(glossy_flag | front)
            self.m_flags = flags

        def lobe_probability(self):
            if self.twin.lobe_sample is None:
                return mi.Float(0.0)
            a_s = self.twin.lobe_albedo(mi, self.params)
            if self.twin.diffuse_albedo is not None:
                a_d = self.twin.diffuse_albedo(mi, self.params)
            else:
                a_d = twins.mean(dr, self.params["kd"])
            total = a_d + a_s
            return dr.select(total > 0, a_s / dr.select(total > 0, total, 1.0), 0.0)

        def _pdf(self, wi, wo, p_lobe):
            pdf = (1.0 - p_lobe) * dr.maximum(wo.z, 0.0) * twins.INV_PI
            if self.twin.lobe_pdf is not None:
                pdf += p_lobe * self.twin.lobe_pdf(mi, self.params, wi, wo)
            return pdf

        def eval_pdf(self, ctx, si, wo, active=True):
            wi = si.wi
            ok = active & (wi.z > 0) & (wo.z > 0)
            # the model's wi is the light side (Mitsuba's wo), its wo the camera side (si.wi)
            value = self.twin.f_r(mi, self.params, wo, wi) * wo.z
            pdf = self._pdf(wi, wo, self.lobe_probability())
            return dr.select(ok, value, 0.0), dr.select(ok, pdf, 0.0)

        def sample(self, ctx, si, sample1, sample2, active=True):
            wi = si.wi
            p_lobe = self.lobe_probability()
            wo = mi.warp.square_to_cosine_hemisphere(sample2)
            lobe_chosen = mi.Bool(False)
            if self.twin.lobe_sample is not None:
                lobe_chosen = sample1 < p_lobe
                wo = dr.select(lobe_chosen, self.twin.lobe_sample(mi, self.params, wi, sample2), wo)
            return self.sampled(ctx, si, wo, lobe_chosen, active)

        def traverse(self, callback):
            for name, value in self.params.items():
                callback.put(name, value, mi.ParamFlags.Differentiable)

        def parameters_changed(self, keys):
            pass

        def to_string(self):
            values = ", ".join(f"{k}={v}" for k, v in self.params.items())
            return f"{plugin_name(self.model.name)}[{values}]"

    class TableBSDF(PluginBSDF):
        """A MERL-format table as a Mitsuba BSDF: nearest bin, missing cells 0, cosine sampling."""

        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            if "values" not in props:
                raise DataFormatError("merl_table: missing 'values' (use table_bsdf_dict)")
            values = props["values"]
            if tuple(values.shape) != (math.prod(MERL_SHAPE), 3):
                raise DataFormatError(
                    f"merl_table: values shape {tuple(values.shape)} != (1458000, 3)"
                )
            self.values = mi.Float(dr.maximum(values.array, 0.0))
            self.m_flags = diffuse_flag | glossy_flag | front
            self.m_components = [self.m_flags]

        def lookup(self, wi, wo):
            return mi.Color3f(
                *(
                    dr.gather(mi.Float, self.values, merl_index(mi, wi, wo) * 3 + c)
                    for c in range(3)
                )
            )

        def eval_pdf(self, ctx, si, wo, active=True):
            wi = si.wi
            ok = active & (wi.z > 0) & (wo.z > 0)
            value = self.lookup(wi, wo) * wo.z
            pdf = dr.maximum(wo.z, 0.0) * twins.INV_PI
            return dr.select(ok, value, 0.0), dr.select(ok, pdf, 0.0)

        def sample(self, ctx, si, sample1, sample2, active=True):
            wo = mi.warp.square_to_cosine_hemisphere(sample2)
            return self.sampled(ctx, si, wo, mi.Bool(False), active)

        def traverse(self, callback):
            callback.put("values", self.values, mi.ParamFlags.NonDifferentiable)

        def parameters_changed(self, keys):
            pass

        def to_string(self):
            return "merl_table[1458000 cells]"

    return AnalyticBSDF, TableBSDF, PluginBSDF


def plugin_base():
    """The plugins' shared base class (a `mi.BSDF`): a subclass defines ``eval_pdf`` and
    ``sample``, and gets ``eval``, ``pdf`` and ``sampled`` (the sample record of a drawn
    direction); for plugins of other modules (`scenes.svbrdf.plugin`)."""
    return _plugin_classes()[2]


def merl_index(mi, wi, wo):
    """Flat MERL index (UInt32) of direction pairs, nearest bin, as in MERL's BRDFRead.cpp.

    index = phi_d + theta_d * 180 + theta_h * 180 * 90 with
    theta_h bin floor(sqrt(theta_h / (pi/2) * 90 * 90)), theta_d bin floor(theta_d / (pi/2) * 90),
    phi_d in [0, pi) (pi added when negative) with bin floor(phi_d / pi * 180), all clamped.
    """
    import drjit as dr

    h = twins.half(dr, mi, wi, wo)
    theta_h = dr.acos(dr.clip(h.z, -1.0, 1.0))
    phi_h = dr.atan2(h.y, h.x)
    # rotate wi by -phi_h about z, then by -theta_h about y
    sp, cp = dr.sincos(phi_h)
    x1 = wi.x * cp + wi.y * sp
    y1 = -wi.x * sp + wi.y * cp
    z1 = wi.z
    st, ct = dr.sincos(theta_h)
    dx = x1 * ct - z1 * st
    dy = y1
    dz = x1 * st + z1 * ct
    theta_d = dr.acos(dr.clip(dz, -1.0, 1.0))
    phi_d = dr.atan2(dy, dx)
    phi_d = dr.select(phi_d < 0, phi_d + dr.pi, phi_d)

    def clamp_int(x, hi):
        return mi.UInt32(dr.clip(mi.Int32(dr.floor(x)), 0, hi))

    i_th = dr.select(
        theta_h <= 0, mi.UInt32(0), clamp_int(dr.sqrt(theta_h / (dr.pi / 2) * 90.0 * 90.0), 89)
    )
    i_td = clamp_int(theta_d / (dr.pi / 2) * 90.0, 89)
    i_pd = clamp_int(phi_d / dr.pi * 180.0, 179)
    return i_pd + i_td * 180 + i_th * 180 * 90


@functools.cache
def _register_once() -> tuple[str, ...]:
    mi = load_mitsuba()
    analytic, table, _ = _plugin_classes()
    missing = [name for name in MODELS if name not in TWINS]
    if missing:
        raise NotImplementedError(f"no Dr.Jit twin for model(s) {', '.join(missing)}")
    names = []
    for model_name in MODELS:
        mi.register_bsdf(
            plugin_name(model_name), functools.partial(analytic, model_name=model_name)
        )
        names.append(plugin_name(model_name))
    mi.register_bsdf(TABLE_PLUGIN, lambda props: table(props))
    return (*names, TABLE_PLUGIN)


def register_plugins() -> tuple[str, ...]:
    """Register one Mitsuba BSDF plugin per registry model plus ``merl_table``; idempotent.

    Returns the registered plugin names.
    """
    return _register_once()
