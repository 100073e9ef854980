"""Old module paths (0.1) kept importable: ``puma_fuzzy.batch`` -> ``puma_fuzzy.sim.batch`` etc.

Importing an old path gives the new module and a :class:`DeprecationWarning` naming it and
the release that removes the old path (:data:`REMOVED_IN`).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType
from typing import Any

MOVED_IN = "0.2.0"
"""The release that moved the modules."""
REMOVED_IN = "0.3.0"
"""The release that removes the old module paths (and every other deprecated name)."""

#: old module (0.1) -> where it lives now
MOVED = {
    "batch": "puma_fuzzy.sim.batch",
    "batch_dynamics": "puma_fuzzy.model.batch_dynamics",
    "compare": "puma_fuzzy.studies.compare",
    "controllers": "puma_fuzzy.control.controllers",
    "disturbances": "puma_fuzzy.sim.disturbances",
    "metrics": "puma_fuzzy.results.metrics",
    "plotting": "puma_fuzzy.viz.plotting",
    "puma600": "puma_fuzzy.model.puma600",
    "result": "puma_fuzzy.results.result",
    "robot": "puma_fuzzy.model.robot",
    "scenarios": "puma_fuzzy.sim.scenarios",
    "scheduler": "puma_fuzzy.control.scheduler",
    "simulate": "puma_fuzzy.sim.simulate",
    "trajectory": "puma_fuzzy.sim.trajectory",
    "uncertainty": "puma_fuzzy.studies.uncertainty",
    "urdf_check": "puma_fuzzy.model.urdf_check",
    "viewer": "puma_fuzzy.viz.viewer",
}


def _warn(old: str, new: str) -> None:
    warnings.warn(
        f"puma_fuzzy.{old} moved to {new} in {MOVED_IN}; import it from there (the old path is "
        f"removed in {REMOVED_IN})",
        DeprecationWarning,
        stacklevel=3,
    )


class _Alias(importlib.abc.Loader):
    def __init__(self, old: str, new: str):
        self.old, self.new = old, new

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        _warn(self.old, self.new)
        return importlib.import_module(self.new)

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run: the module is the new one, already executed."""


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname: str, path: Any, target: Any = None) -> Any:
        prefix, _, old = fullname.partition(".")
        if prefix != "puma_fuzzy" or old not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, _Alias(old, MOVED[old]))


#: old modules whose name is also a function of the package (``pf.simulate``, ``pf.compare``)
SHADOWED = ("simulate", "compare")


def install() -> None:
    """Put the alias finder on ``sys.meta_path`` (once).

    The old modules named like a package function are registered up front: importing a new
    entry of ``sys.modules`` would rebind ``puma_fuzzy.simulate`` from the function to the module.
    """
    for old in SHADOWED:
        sys.modules.setdefault(f"puma_fuzzy.{old}", importlib.import_module(MOVED[old]))
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())


def module_attribute(name: str) -> ModuleType:
    """``puma_fuzzy.<old module>`` as an attribute (e.g. ``pf.batch``), with the warning."""
    _warn(name, MOVED[name])
    return importlib.import_module(MOVED[name])
