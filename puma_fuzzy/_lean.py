"""``lean``: numba's njit, cached, without reference counting (``_nrt=False``).

For compiled code that allocates nothing and returns no new array (the simulation kernel, its
helpers, the fuzzy engine's per-sample kernels): there, the atomic reference counts of array
arguments and views cost more than the arithmetic.

The rule (tests/test_lean_rule.py): a lean function calls only lean or inlined numba
functions. Numba compiles an unflagged callee with its caller's flags and keeps that version,
in memory and in the cache, for every caller; a reference-counted caller given the lean copy
releases views it never held.
"""

from __future__ import annotations

from typing import Any

from numba import njit

__all__ = ["lean"]


def lean(fn: Any = None, **options: Any) -> Any:
    """``@lean`` or ``@lean(signature, error_model=...)``: njit(cache=True, _nrt=False)."""
    if fn is not None and callable(fn) and not options:
        return njit(cache=True, _nrt=False)(fn)  # type: ignore[call-overload]
    if fn is not None:
        options["signature_or_function"] = fn
    return njit(cache=True, _nrt=False, **options)  # type: ignore[call-overload]
