"""Textured Mitsuba plugins of the registry models: every parameter may be a texture.

``brdf_sv_<model>`` (``-`` -> ``_``, registered by `register_svbrdf_plugins`) evaluates the
model's Dr.Jit twin (`scenes.mitsuba.plugins.TWINS`, the same f_r, sampling and pdf as the
uniform ``brdf_<model>`` plugins) with each parameter looked up at the hit's ``si.uv``: a
parameter given as a texture (a ``bitmap``, `bitmap_dict`) is evaluated per lane (RGB for
colours, its first channel otherwise), one given as a number or RGB triple is a constant.
Conventions are the uniform plugins': the model's wi is Mitsuba's ``wo`` (the light side),
its wo is ``si.wi`` (the camera side); one-sided, front side only.

A normal map wraps the plugin in Mitsuba's own ``normalmap`` BSDF with
``use_shadowing_function`` and ``flip_invalid_normals`` off, so that the image is exactly the
BRDF in the perturbed frame: f_r(wi', wo') cos(theta_i') (Mitsuba 3.7's defaults add a
terminator-softening factor and flip normals that face away from the camera).

`textured_bsdf_dict(maps)` builds the dict of an `SVMaps` (bitmaps from arrays, nearest
texel lookup: a texel's parameters are constant over it); `textured_bsdf_files` the same from
EXR files on disk, for scene files.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping

import numpy as np

from brdf.registry import MODELS, get_model
from export.mitsuba_textures import textured_plugin_name as sv_plugin_name

from ..mitsuba.loader import load_mitsuba
from ..mitsuba.plugins import TWINS, plugin_base

FILTER = "nearest"
"""Bitmap lookup of every map: a texel is constant over its square."""


def bitmap_dict(array: np.ndarray) -> dict:
    """A Mitsuba ``bitmap`` texture of an (H, W, C) array (C = 1 or 3), raw (linear, no sRGB
    decoding), nearest lookup, row 0 at v = 0."""
    mi = load_mitsuba()
    data = np.ascontiguousarray(np.asarray(array, dtype=np.float32))
    if data.shape[-1] == 1:
        data = np.repeat(data, 3, axis=-1)
    return {"type": "bitmap", "data": mi.TensorXf(data), "raw": True, "filter_type": FILTER,
            "wrap_mode": "clamp"}  # fmt: skip


def bitmap_file_dict(path) -> dict:
    """A ``bitmap`` texture of a linear EXR file (raw, nearest, clamp)."""
    return {"type": "bitmap", "filename": str(path), "raw": True, "filter_type": FILTER,
            "wrap_mode": "clamp"}  # fmt: skip


def normal_map_dict(bsdf: Mapping, normals: dict) -> dict:
    """Mitsuba's ``normalmap`` around `bsdf`; `normals` the bitmap dict of 0.5 + 0.5 n."""
    return {"type": "normalmap", "normalmap": normals, "bsdf": dict(bsdf),
            "use_shadowing_function": False, "flip_invalid_normals": False}  # fmt: skip


def encode_normals(normal: np.ndarray) -> np.ndarray:
    """0.5 + 0.5 n of unit normals (H, W, 3), the colour a normal map stores."""
    return 0.5 + 0.5 * np.asarray(normal, dtype=np.float64)


def textured_bsdf_dict(maps) -> dict:
    """The Mitsuba BSDF dict of an `SVMaps` (its normal map through ``normalmap``)."""
    register_svbrdf_plugins()
    bsdf = {"type": sv_plugin_name(maps.model)}
    for name, array in maps.params.items():
        bsdf[name] = bitmap_dict(array)
    if maps.normal is None:
        return bsdf
    return normal_map_dict(bsdf, bitmap_dict(encode_normals(maps.normal)))


def textured_bsdf_files(model_name: str, files: Mapping[str, object], normal=None) -> dict:
    """The BSDF dict of maps on disk: parameter name -> EXR file, `normal` the EXR of the
    encoded normal map (0.5 + 0.5 n) or None."""
    bsdf = {"type": sv_plugin_name(model_name)}
    for name, path in files.items():
        bsdf[name] = bitmap_file_dict(path)
    if normal is None:
        return bsdf
    return normal_map_dict(bsdf, bitmap_file_dict(normal))


@functools.cache
def _textured_class():
    mi = load_mitsuba()
    import drjit as dr

    diffuse_flag = mi.BSDFFlags.DiffuseReflection
    glossy_flag = mi.BSDFFlags.GlossyReflection
    front = mi.BSDFFlags.FrontSide
    inv_pi = 1.0 / np.pi

    class TexturedBSDF(plugin_base()):
        """A registry model with texture-valued parameters (see the module docstring)."""

        def __init__(self, props, model_name):
            mi.BSDF.__init__(self, props)
            self.model = get_model(model_name)
            self.twin = TWINS[model_name]
            defaults = self.model.default_params()
            self.textures, self.constants = {}, {}
            for p in self.model.parameters:
                value = props[p.name] if p.name in props else defaults[p.name]
                if isinstance(value, mi.Texture):
                    self.textures[p.name] = value
                elif p.colour:
                    self.constants[p.name] = mi.Color3f(*(float(v) for v in np.broadcast_to(
                        np.asarray(value, dtype=np.float64), (3,))))  # fmt: skip
                else:
                    self.constants[p.name] = mi.Float(float(value))
            self.colour = {p.name: p.colour for p in self.model.parameters}
            self.m_components = [diffuse_flag | front]
            flags = diffuse_flag | front
            if self.twin.lobe_sample is not None:
                flags = flags | glossy_flag
                self.m_components.append(glossy_flag | front)
            self.m_flags = flags

        def params_at(self, si, active):
            params = dict(self.constants)
            for name, texture in self.textures.items():
                if self.colour[name]:
                    params[name] = mi.Color3f(texture.eval(si, active))
                else:
                    params[name] = texture.eval_1(si, active)
            return params

        def lobe_probability(self, params):
            if self.twin.lobe_sample is None:
                return mi.Float(0.0)
            a_s = self.twin.lobe_albedo(mi, params)
            if self.twin.diffuse_albedo is not None:
                a_d = self.twin.diffuse_albedo(mi, params)
            else:
                kd = params["kd"]
                a_d = (kd.x + kd.y + kd.z) / 3.0
            total = a_d + a_s
            return dr.select(total > 0, a_s / dr.select(total > 0, total, 1.0), 0.0)

        def _pdf(self, params, wi, wo, p_lobe):
            pdf = (1.0 - p_lobe) * dr.maximum(wo.z, 0.0) * inv_pi
            if self.twin.lobe_pdf is not None:
                pdf += p_lobe * self.twin.lobe_pdf(mi, params, wi, wo)
            return pdf

        def eval_pdf(self, ctx, si, wo, active=True):
            wi = si.wi
            ok = active & (wi.z > 0) & (wo.z > 0)
            params = self.params_at(si, ok)
            value = self.twin.f_r(mi, params, wo, wi) * wo.z
            pdf = self._pdf(params, wi, wo, self.lobe_probability(params))
            return dr.select(ok, value, 0.0), dr.select(ok, pdf, 0.0)

        def sample(self, ctx, si, sample1, sample2, active=True):
            wi = si.wi
            params = self.params_at(si, active)
            p_lobe = self.lobe_probability(params)
            wo = mi.warp.square_to_cosine_hemisphere(sample2)
            lobe_chosen = mi.Bool(False)
            if self.twin.lobe_sample is not None:
                lobe_chosen = sample1 < p_lobe
                wo = dr.select(lobe_chosen, self.twin.lobe_sample(mi, params, wi, sample2), wo)
            return self.sampled(ctx, si, wo, lobe_chosen, active)

        def traverse(self, callback):
            for name, texture in self.textures.items():
                callback.put(name, texture, mi.ParamFlags.Differentiable)
            for name, value in self.constants.items():
                callback.put(name, value, mi.ParamFlags.Differentiable)

        def parameters_changed(self, keys):
            pass

        def to_string(self):
            maps = ", ".join(self.textures)
            return f"{sv_plugin_name(self.model.name)}[textures: {maps}]"

    return TexturedBSDF


@functools.cache
def _register_once() -> tuple[str, ...]:
    mi = load_mitsuba()
    textured = _textured_class()
    names = []
    for model_name in MODELS:
        mi.register_bsdf(
            sv_plugin_name(model_name), functools.partial(textured, model_name=model_name)
        )
        names.append(sv_plugin_name(model_name))
    return tuple(names)


def register_svbrdf_plugins() -> tuple[str, ...]:
    """Register ``brdf_sv_<model>`` for every registry model (idempotent); the plugin names."""
    return _register_once()
