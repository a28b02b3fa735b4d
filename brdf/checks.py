"""Argument checks shared by every package: one validator per option, one message each.

Each returns the checked value or raises `InvalidParameterError` naming the argument and
the allowed range.
"""

from __future__ import annotations

import math

from .errors import InvalidParameterError

BIN_POSITIONS = ("centre", "edge")
"""Where a MERL cell's direction pair sits in its bin (`brdf.merl_grid`)."""


def check_bin_position(bin_position: object) -> None:
    if bin_position not in BIN_POSITIONS:
        raise InvalidParameterError(
            f"bin position: {bin_position!r}, expected one of {', '.join(BIN_POSITIONS)}"
        )


MAX_SEED = 2**32 - 1
MAX_STRIDE = 45
"""A MERL grid stride above 45 leaves fewer than two theta_h bins."""


def check_integer(name: str, value: object, lower: int, upper: int | None = None) -> int:
    """`value` as an int in [lower, upper] (no upper bound when None)."""
    if isinstance(value, bool) or not _is_integral(value):
        raise InvalidParameterError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if value < lower or (upper is not None and value > upper):
        allowed = f">= {lower}" if upper is None else f"in [{lower}, {upper}]"
        raise InvalidParameterError(f"{name} must be {allowed}, got {value}")
    return value


def _is_integral(value: object) -> bool:
    try:
        return float(value) == int(value)  # ints and numpy integers, not 2.5 or "3"
    except (TypeError, ValueError, OverflowError):
        return False


def check_seed(seed: object) -> int:
    return check_integer("seed", seed, 0, MAX_SEED)


def check_stride(stride: object) -> int:
    """A MERL grid stride: every `stride`-th cell along each axis."""
    return check_integer("stride", stride, 1, MAX_STRIDE)


def check_finite(
    name: str, value: object, lower: float = -math.inf, upper: float = math.inf
) -> float:
    """`value` as a finite float in [lower, upper]."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number) or not lower <= number <= upper:
        raise InvalidParameterError(
            f"{name} must be a finite number in [{lower:g}, {upper:g}], got {value}"
        )
    return number
