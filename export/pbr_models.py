"""The models with a GGX lobe or none, which the physically based material formats take."""

PBR_MODELS = ("lambert", "ggx", "ggx-f82", "gltf", "gltf-clearcoat", "ggx-two-lobe")
"""The models the MaterialX (OpenPBR) and USD (UsdPreviewSurface) exports take: those with a
GGX lobe or none (the Phong family and Beckmann's Torrance-Sparrow have no such lobe)."""
