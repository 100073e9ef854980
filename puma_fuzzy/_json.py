"""Strict JSON for every file the toolkit writes (internal).

RFC 8259 JSON has no NaN or infinity; Python's ``json`` writes them as the bare words
``NaN`` and ``Infinity``, which strict parsers (JavaScript's ``JSON.parse``, ``jq``, Go,
Rust's serde) reject. :func:`dumps` writes every non-finite float as ``null`` and proves it
with ``allow_nan=False``. A reader of these files maps ``null`` in a numeric field back to
"not a number" (a metric with no value: a diverged plant, no sample after the transient)
or, for a settling time, to "never settled" (documented per file in the docs).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["dumps", "finite_or_none"]


def finite_or_none(obj: Any, default: Callable[[Any], Any] | None = None) -> Any:
    """Return ``obj`` with NaN/inf floats replaced by None, numpy values made plain."""
    if obj is None or isinstance(obj, (str, bool, int)) and not isinstance(obj, float):
        return obj
    if isinstance(obj, float):  # np.float64 too
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_or_none(v, default) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_none(v, default) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite_or_none(obj.tolist(), default)
    if isinstance(obj, np.generic):
        return finite_or_none(obj.item(), default)
    if default is not None:
        return finite_or_none(default(obj), default)
    raise TypeError(f"Object of type {type(obj).__name__} is not JSON serializable")


def dumps(obj: Any, *, default: Callable[[Any], Any] | None = None, **kwargs: Any) -> str:
    """``json.dumps`` of ``obj`` with NaN and +-inf written as ``null`` (strict JSON)."""
    return json.dumps(finite_or_none(obj, default), allow_nan=False, **kwargs)
