"""Small eager validators shared by the builders (host side, before jit)."""

from __future__ import annotations

import numpy as np

from jaxhybrid.errors import InvalidInputError


def as_finite_array(field: str, value, *, ndim: int | None = None, shape: tuple | None = None) -> np.ndarray:
    """Return ``value`` as a float NumPy array, raising if it is non-finite or badly shaped.

    ``shape`` may hold ``None`` for free axes.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(field, f"cannot be read as a numeric array ({exc})") from None
    if ndim is not None and arr.ndim != ndim:
        raise InvalidInputError(field, f"expected {ndim} dimensions, got shape {arr.shape}")
    if shape is not None:
        if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
            want = tuple("*" if s is None else s for s in shape)
            raise InvalidInputError(field, f"expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise InvalidInputError(field, f"contains {bad} NaN/inf value(s)")
    return arr


def positive(field: str, value, *, allow_zero: bool = False) -> np.ndarray:
    """Check that every entry of ``value`` is finite and > 0 (or >= 0)."""
    arr = as_finite_array(field, value)
    ok = np.all(arr >= 0) if allow_zero else np.all(arr > 0)
    if not ok:
        raise InvalidInputError(field, f"must be {'non-negative' if allow_zero else 'positive'}, got {arr.tolist()}")
    return arr
