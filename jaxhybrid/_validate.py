"""Eager validators shared by the builders and the eager entry points (host side, before jit).

Every check raises :class:`~jaxhybrid.errors.InvalidInputError` naming the field. Three families:

* integers are integers (:func:`integer`: ``2.5`` and ``True`` are refused, ``2.0`` is not an int);
* ranges are ranges (:func:`positive`, :func:`in_range`, :func:`interval`);
* shapes name expected vs got (:func:`check_shape`, :func:`as_finite_array`).

Traceability: :func:`check_shape` and :func:`as_finite_array` accept JAX tracers; the shape is
checked (it is static, so the check is free under jit) but value checks (finiteness, ranges) are
skipped for tracers, whose values are unknown at trace time.
"""

from __future__ import annotations

import math
import numbers

import jax
import numpy as np

from jaxhybrid.errors import InvalidInputError


def is_tracer(value) -> bool:
    """Whether ``value`` is a JAX tracer (a value unknown until run time)."""
    return isinstance(value, jax.core.Tracer)


def _describe_shape(shape) -> str:
    """``(None, 3)`` -> ``"(*, 3)"`` (``*``: any size)."""
    items = ["*" if s is None else str(s) for s in shape]
    return "(" + ", ".join(items) + (",)" if len(items) == 1 else ")")


def check_shape(field: str, value, shape: tuple):
    """Raise unless ``value.shape`` matches ``shape`` (``None`` entries are free axes).

    Works on NumPy arrays, JAX arrays and tracers (only the static shape is read). The message
    shows the expected and the actual shape.
    """
    got = tuple(np.shape(value))
    if len(got) != len(shape) or any(s is not None and s != g for s, g in zip(shape, got)):
        raise InvalidInputError(field, f"expected shape {_describe_shape(shape)}, got {got}")
    return value


def as_finite_array(field: str, value, *, ndim: int | None = None, shape: tuple | None = None) -> np.ndarray:
    """Return ``value`` as a float NumPy array, raising if it is non-finite or badly shaped.

    ``shape`` may hold ``None`` for free axes. A tracer is returned as it is after the shape checks
    (its values cannot be checked at trace time).
    """
    if is_tracer(value):
        if ndim is not None and value.ndim != ndim:
            raise InvalidInputError(field, f"expected {ndim} dimensions, got shape {value.shape}")
        if shape is not None:
            check_shape(field, value, shape)
        return value
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(field, f"cannot be read as a numeric array ({exc})") from None
    if ndim is not None and arr.ndim != ndim:
        raise InvalidInputError(field, f"expected {ndim} dimensions, got shape {arr.shape}")
    if shape is not None:
        check_shape(field, arr, shape)
    if not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise InvalidInputError(field, f"contains {bad} NaN/inf value(s)")
    return arr


def integer(field: str, value, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """Return ``value`` as a Python int; it must be an integer (not a bool, not a float like 2.5 or 2.0).

    NumPy integers and 0-d integer arrays are accepted.
    """
    if isinstance(value, np.ndarray) and value.shape == () and np.issubdtype(value.dtype, np.integer):
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InvalidInputError(field, f"must be an integer, got {value!r} ({type(value).__name__})")
    value = int(value)
    if minimum is not None and value < minimum:
        raise InvalidInputError(field, f"must be an integer >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise InvalidInputError(field, f"must be an integer <= {maximum}, got {value}")
    return value


def scalar(field: str, value) -> float:
    """Return a finite real scalar as a float (bools and non-scalars are refused)."""
    if isinstance(value, (bool, str, bytes)):
        raise InvalidInputError(field, f"must be a number, got {value!r}")
    arr = as_finite_array(field, value, ndim=0)
    if is_tracer(arr):
        return arr
    return float(arr)


def positive(field: str, value, *, allow_zero: bool = False) -> np.ndarray:
    """Check that every entry of ``value`` is finite and > 0 (or >= 0). Tracers pass unchecked."""
    arr = as_finite_array(field, value)
    if is_tracer(arr):
        return arr
    ok = np.all(arr >= 0) if allow_zero else np.all(arr > 0)
    if not ok:
        raise InvalidInputError(field, f"must be {'non-negative' if allow_zero else 'positive'}, got {arr.tolist()}")
    return arr


def in_range(field: str, value, low: float = -math.inf, high: float = math.inf, *,
             low_open: bool = False, high_open: bool = False) -> np.ndarray:
    """Check that every entry of ``value`` is finite and in the interval ``low .. high``.

    The bounds are closed unless ``low_open`` / ``high_open``. Tracers pass unchecked.
    """
    arr = as_finite_array(field, value)
    if is_tracer(arr):
        return arr
    ok_low = arr > low if low_open else arr >= low
    ok_high = arr < high if high_open else arr <= high
    if not (np.all(ok_low) and np.all(ok_high)):
        interval_text = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise InvalidInputError(field, f"must lie in {interval_text}, got {arr.tolist()}")
    return arr


def interval(field: str, low, high) -> tuple[np.ndarray, np.ndarray]:
    """Check that ``low <= high`` entrywise (a range is a range); the message lists the bad entries."""
    lo, hi = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    bad = np.flatnonzero(np.broadcast_to(lo > hi, np.broadcast_shapes(lo.shape, hi.shape)).reshape(-1))
    if bad.size:
        raise InvalidInputError(field, f"lower bound above upper bound at {bad.tolist()}")
    return lo, hi


def check_samples(field: str, values, *, where: str = "", what: str = "", names=None, dtype=np.float32) -> np.ndarray:
    """Refuse NaN/inf and magnitudes ``dtype`` cannot hold (float32: above 3.4e38, e.g. 1e300), naming
    the first offending entry by demo, row and column; returns ``values`` as a float64 array.

    ``values`` is one demonstration, (N,) or (N, C) samples, or -- with ``names`` given (possibly
    empty) -- a stacked set (M, N) / (M, N, C) whose leading axis is the demonstration (``names[i]``
    shown where known). ``where`` (e.g. the file and demo) and ``what`` (e.g. ``"joints"``) start
    the message. Checked in float64, before a cast to ``dtype`` would turn the value into inf.
    """
    arr = np.asarray(values, dtype=np.float64)
    limit = float(np.finfo(dtype).max)
    checks = ((~np.isfinite(arr), "a NaN/inf value"),
              (np.isfinite(arr) & (np.abs(arr) > limit), f"a value beyond the {np.dtype(dtype).name} range (|x| > {limit:.3g})"))
    for bad, kind in checks:
        if not bad.any():
            continue
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        head = [f"{where}:"] if where else []
        pos = idx
        if names is not None:
            head.append(f"demo {idx[0]}" + (f" ({names[idx[0]]!r})" if idx[0] < len(names) else ""))
            pos = idx[1:]
        if what:
            head.append(what)
        loc = (f" at row {pos[0]}" + (f", column {pos[1]}" if len(pos) > 1 else "")) if pos else ""
        head.append(f"has {kind}{loc} (value {arr[idx]:.6g}; {int(bad.sum())} such value(s) in all)")
        raise InvalidInputError(field, " ".join(head))
    return arr
