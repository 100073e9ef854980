"""Exceptions of puma_fuzzy.

Every error the toolkit raises on purpose derives from :class:`PumaFuzzyError`.
Argument errors also derive from :class:`ValueError` (or :class:`TypeError`), so
callers that catch the builtin types keep working. Messages name the offending
value, what was expected, and how to fix it.
"""

from __future__ import annotations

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


class ViewerError(PumaFuzzyError, RuntimeError):
    """The meshcat viewer could not be started, reached, or timed out."""


class MissingDependencyError(PumaFuzzyError, ImportError):
    """An optional dependency is not installed; the message says what to install."""
