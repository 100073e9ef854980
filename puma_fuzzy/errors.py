"""Exceptions of puma_fuzzy.

Every error the toolkit raises on purpose derives from :class:`PumaFuzzyError`.
Argument errors also derive from :class:`ValueError` (or :class:`TypeError`), so
callers that catch the builtin types keep working. Messages name the offending
value, what was expected, and how to fix it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


class PumaFuzzyError(Exception):
    """Base class of every error raised on purpose by puma_fuzzy."""


class InputError(PumaFuzzyError, ValueError):
    """An array argument has the wrong shape or holds NaN/inf."""


class ModelError(PumaFuzzyError, ValueError):
    """A robot description is malformed or physically impossible.

    Attributes:
        element: name of the link or joint at fault (None when the file itself is).

    """

    def __init__(self, message: str, element: str | None = None):
        super().__init__(message)
        self.element = element

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as the constructor call (an error raised in a worker process arrives whole)."""
        return (type(self), (str(self), self.element))


class NativeUnavailable(PumaFuzzyError):
    """A model's generated dynamics cannot be had; the message says why.

    Not a failure of a run: the simulator then reaches the model through Pinocchio's bindings.
    """


class UnsupportedJointError(ModelError):
    """A joint the toolkit cannot simulate faithfully (floating, planar, spherical, mimic).

    Attributes:
        element: the joint's name (as for :class:`ModelError`).
        joint_type: its URDF type (``"floating"``, ``"planar"``) or Pinocchio joint model
            (``"JointModelFreeFlyer"``), or ``"mimic"`` for a joint that mimics another.

    """

    def __init__(self, message: str, element: str | None = None, joint_type: str = ""):
        super().__init__(message, element)
        self.joint_type = joint_type

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as the constructor call."""
        return (type(self), (str(self), self.element, self.joint_type))


class FuzzyError(PumaFuzzyError, ValueError):
    """A fuzzy system, set, rule base or gain schedule is ill-defined."""


class ConfigurationError(PumaFuzzyError, ValueError):
    """A simulation, controller, scenario or trajectory setting is invalid."""


class DivergenceError(PumaFuzzyError, RuntimeError):
    """A simulation produced a non-finite or exploding state.

    Attributes:
        time: simulation time (s) of the first bad step.
        joint: index of the first joint whose state went bad.
        result: the result up to (not including) the bad step; nothing computed is lost.

    """

    def __init__(self, message: str, time: float, joint: int, result: Any = None):
        super().__init__(message)
        self.time = time
        self.joint = joint
        self.result = result

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as the constructor call (an error raised in a worker process arrives whole)."""
        return (type(self), (str(self), self.time, self.joint, self.result))


class WorkersLost(PumaFuzzyError, RuntimeError):
    """Workers died (killed, out of memory) and some of their work was lost.

    Raised by :func:`~puma_fuzzy.studies.executors.run_tasks` (tasks on an executor) and by
    :func:`~puma_fuzzy.simulate_batch` (a forked batch worker; ``done`` and ``lost`` then
    index workers, and ``partial`` is the BatchResult whose lost plants are NaN). Each lost
    task was resubmitted once where the executor still accepted work (a dask Client does; a
    broken ``ProcessPoolExecutor`` does not). The finished results are kept, as for Ctrl-C.

    Attributes:
        done: results of the finished tasks by task index.
        n_tasks: number of tasks submitted.
        lost: indices of the tasks that never finished.
        partial: what the study made of ``done`` (a MonteCarloResult, a TuningResult,
            compare's partial metrics), set by the study that raised it; None here.

    """

    def __init__(
        self,
        done: dict[int, Any],
        n_tasks: int,
        lost: Sequence[int],
        cause: str = "",
        message: str | None = None,
    ):
        shown = ", ".join(str(i) for i in list(lost)[:10]) + (", ..." if len(lost) > 10 else "")
        super().__init__(
            message
            or f"workers of the executor died: {len(lost)} of {n_tasks} tasks lost (tasks "
            f"{shown}; retried once where the executor allowed{'; ' + cause if cause else ''}); "
            f"the {len(done)} finished results are in .done (by task index) and the study's "
            "partial result in .partial: rerun the lost ones on a fresh executor (a "
            "ProcessPoolExecutor whose worker died is broken for good), or give the workers "
            "more memory"
        )
        self.done = done
        self.n_tasks = n_tasks
        self.lost = list(lost)
        self.partial: Any = None

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as the constructor call (``partial`` is not kept)."""
        return (type(self), (self.done, self.n_tasks, self.lost, "", str(self)))


class ViewerError(PumaFuzzyError, RuntimeError):
    """The meshcat viewer could not be started, reached, or timed out."""


class MissingDependencyError(PumaFuzzyError, ImportError):
    """An optional dependency is not installed; the message says what to install."""
