"""Argument checks shared by the whole package (internal).

Each function returns a clean float64 array or raises :class:`~puma_fuzzy.errors.InputError`
(a ``ValueError``) naming the argument, the shape expected, and the value at fault.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ConfigurationError, InputError


def _first_bad(x: np.ndarray) -> str:
    """Describe the first non-finite entry of ``x``, e.g. ``nan at index 2``."""
    if x.ndim == 0:
        return f"{float(x)}"
    index = tuple(int(i) for i in np.argwhere(~np.isfinite(x))[0])
    return f"{float(x[index])} at index {index if len(index) > 1 else index[0]}"


def _real(name: str, x: Any, expected: str) -> np.ndarray:
    """Return ``x`` as float64; complex, string or non-numeric values raise InputError.

    numpy would drop an imaginary part with only a ComplexWarning and parse strings
    as numbers; both are refused here.
    """
    try:
        arr = x if isinstance(x, np.ndarray) else np.asarray(x)
        kind = arr.dtype.kind
        if kind == "c":
            raise InputError(
                f"{name} must be real ({expected}); got complex values {x!r}: pass "
                f"np.real(...) if the imaginary parts are meant to be zero"
            )
        if kind in "USV":
            raise InputError(
                f"{name} must be a numeric array ({expected}); got {x!r} ({arr.dtype})"
            )
        return np.asarray(arr, dtype=np.float64)
    except InputError:
        raise
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputError(f"{name} must be a numeric array ({expected}); got {x!r}") from exc


def state_array(name: str, x: Any, n: int) -> np.ndarray:
    """Return ``x`` as a finite float64 array of shape (n,) or (B, n).

    Raises:
        InputError: wrong shape, or NaN/inf anywhere.

    """
    arr = _real(name, x, f"shape ({n},) or (B, {n})")
    if arr.ndim not in (1, 2) or arr.shape[-1] != n:
        raise InputError(
            f"{name} must have shape ({n},) for one state or (B, {n}) for a batch; "
            f"got shape {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise InputError(f"{name} must be finite; got {_first_bad(arr)}")
    return arr


def finite_array(name: str, x: Any) -> np.ndarray:
    """Return ``x`` as a float64 array of any shape, rejecting NaN/inf."""
    arr = _real(name, x, "real numbers")
    if not np.isfinite(arr).all():
        raise InputError(f"{name} must be finite; got {_first_bad(arr)}")
    return arr


def per_joint(
    name: str, value: Any, n: int, *, positive: bool = False, nonnegative: bool = False
) -> np.ndarray:
    """Broadcast a scalar or a length-n sequence to a float64 array of shape (n,).

    Raises:
        InputError: wrong length, non-finite, or violating the sign requirement.

    """
    arr = finite_array(name, value)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.shape != (n,):
        raise InputError(
            f"{name} must be a scalar or have shape ({n},) (one value per joint); "
            f"got shape {arr.shape}"
        )
    if positive and not (arr > 0).all():
        raise InputError(f"{name} must be > 0 for every joint; got {arr.tolist()}")
    if nonnegative and not (arr >= 0).all():
        raise InputError(f"{name} must be >= 0 for every joint; got {arr.tolist()}")
    return arr.copy()


def positive_time(name: str, value: Any) -> float:
    """Return ``value`` as a finite time > 0 (s), or raise ConfigurationError naming it."""
    if isinstance(value, (complex, np.complexfloating)) or (
        isinstance(value, np.ndarray) and value.dtype.kind == "c"
    ):
        raise ConfigurationError(f"{name} must be a real time in s; got complex {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{name} must be a time in s; got {value!r}") from exc
    if not (math.isfinite(x) and x > 0):
        raise ConfigurationError(f"{name} must be finite and > 0 (s); got {value!r}")
    return x


def whole_number(name: str, value: Any, lo: int, fix: str = "") -> int:
    """Return ``value`` as an int >= lo; bools, fractions and text raise ConfigurationError."""
    tail = f": {fix}" if fix else ""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigurationError(f"{name} must be an integer >= {lo}; got {value!r}{tail}")
    if value < lo:
        raise ConfigurationError(f"{name} must be >= {lo}; got {value!r}{tail}")
    return int(value)


def positive_number(name: str, value: Any, what: str = "a finite number", fix: str = "") -> float:
    """Return ``value`` as a finite float > 0, or raise ConfigurationError naming it.

    The message reads ``{name} must be {what} > 0{fix}; got {value!r}``; bools and text raise.
    """
    try:
        x = math.nan if isinstance(value, (bool, str)) else float(value)
    except (TypeError, ValueError):
        x = math.nan
    if not (math.isfinite(x) and x > 0):
        raise ConfigurationError(f"{name} must be {what} > 0{fix}; got {value!r}")
    return x


def real_number(name: str, value: Any, unit: str, fix: str = "") -> float:
    """Return ``value`` as a float (inf allowed: callers check the range), one real number.

    Bools, text, complex numbers and arrays raise ConfigurationError naming ``name`` and unit.
    """
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not ok:
        tail = f". {fix}" if fix else ""
        raise ConfigurationError(f"{name} must be one real number ({unit}); got {value!r}{tail}")
    return float(value)


def whole_steps(name: str, span: float, dt: float, what: str) -> int:
    """Return span / dt as an int >= 1, or raise ConfigurationError if it is not whole."""
    n = int(round(span / dt))
    if n < 1 or abs(n * dt - span) > 1e-9 * max(1.0, span):
        raise ConfigurationError(
            f"{name}={span!r} s must be a whole multiple of {what}={dt!r} s "
            f"(nearest: {max(n, 1) * dt!r} s); change one of them"
        )
    return n


def grid_samples(what: str, x: Any, t: np.ndarray, n: int, *, hint: str = "") -> np.ndarray:
    """Return samples ``x`` of a signal on the time grid ``t`` as C-contiguous (T, n) float64.

    Raises:
        InputError: wrong shape, or the first non-finite sample, named by its time and joint
            (``hint`` is appended to that message: how to fix it).

    """
    arr = np.ascontiguousarray(_real(what, x, f"shape ({t.size}, {n})"))
    if arr.shape != (t.size, n):
        raise InputError(
            f"{what} on {t.size} times must have shape ({t.size}, {n}) (one value per joint); "
            f"got {arr.shape}"
        )
    bad = ~np.isfinite(arr)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise InputError(
            f"{what} is not finite at t={t[k]:.6g} s, joint {j}: {float(arr[k, j])}{hint}"
        )
    return arr
