"""Views: matplotlib figures, the meshcat viewer and the notebook gain explorer.

They only read results. ``pf.viz.explore`` (:mod:`.explorer`, needs ipywidgets) is imported
on first use, so ``import puma_fuzzy`` needs neither ipywidgets nor matplotlib.
"""

from __future__ import annotations

from typing import Any


def __getattr__(name: str) -> Any:
    """``explore`` and ``GainExplorer`` from :mod:`.explorer`, imported on first use."""
    if name in ("explore", "GainExplorer"):
        from . import explorer

        return getattr(explorer, name)
    raise AttributeError(f"module 'puma_fuzzy.viz' has no attribute {name!r}")
