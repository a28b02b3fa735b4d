"""The Mitsuba side: data synthesis, plugins, scenes and renders.

Mitsuba is loaded only when a function here first needs it (`load_mitsuba`).
"""

from ._mitsuba import VARIANT, load_mitsuba

__all__ = ["VARIANT", "load_mitsuba"]
