"""Named, documented simulation scenarios: small frozen objects a user can copy and change.

Each :class:`Scenario` says how the plant differs from the controller's model (the nominal
Puma), which reference to track, the disturbance, and the integration settings. Copy one
with :func:`dataclasses.replace`, e.g. ``replace(SCENARIOS["paper"], integrator="rk4")``.

==============  ===========================================================================
``exact``       plant = controller model (friction compensated): the textbook case where
                the error obeys e'' + Kv e' + Kp e = 0 exactly.
``friction``    the plant has Table I friction (Fv v + Fc sign v); the controller does not
                model it (no friction compensation).
``mass``        link masses (and inertias) of the plant 20 % above the model and a 2 kg
                payload at the wrist centre that the controller does not know.
``disturbance`` exact model plus an external step torque [8, 15, 3] N m from t = 3 s.
``paper``       our reading of the paper's Section IV: paper trajectory in DEGREES, arm at
                rest at q = 0 (initial error [3, 6, 9] deg), Table I friction in the plant
                and compensated by the CTC (eq. 2 includes F), classical gains Kp = 300,
                Kv = 35; 10 s.
``saturated``   ``paper`` with every torque clipped at the URDF effort limits
                (97.6, 186.4, 89.4 N m): high gains cannot buy torque the motors lack.
==============  ===========================================================================

All scenarios integrate with semi-implicit Euler at dt = 1 ms (the controller runs every
step, i.e. a 1 kHz zero-order hold) for 10 s, and settle to a 0.1 deg band.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigurationError
from ..results.metrics import DEFAULT_BAND, DEFAULT_TRANSIENT
from .disturbances import StepDisturbance
from .simulate import CONTROL_MODES, INTEGRATORS, simulate
from .trajectory import PaperTrajectory, as_trajectory

__all__ = ["SCENARIOS", "Scenario", "get_scenario", "scenario_names"]


@dataclass(frozen=True)
class Scenario:
    """A closed-loop experiment: plant/model mismatch, reference, disturbance, integration.

    Plant fields describe the TRUE robot relative to the controller's nominal model:
    ``plant_mass_scale`` (masses and inertias), ``plant_payload_mass`` (kg at the end effector),
    ``plant_friction_scale``. ``friction_compensation`` says whether the controller adds its
    model's friction. Times in s, band in rad.
    """

    name: str
    description: str
    trajectory: Any = field(default_factory=PaperTrajectory)
    t_final: float = 10.0  # s
    dt: float = 1e-3  # s
    integrator: str = "euler"
    control: str = "continuous"
    control_dt: float | None = None  # s, for control="zoh"
    q0: Any = None  # rad; None: at rest at q = 0; "reference": on the reference, q_d(0), v_d(0)
    v0: Any = None  # rad/s
    plant_mass_scale: float = 1.0
    plant_payload_mass: float = 0.0  # kg
    plant_friction_scale: float = 1.0
    friction_compensation: bool = True
    disturbance: Any = None
    noise: Any = None
    torque_limit: Any = None  # None, "urdf" or N m per joint
    band: float = DEFAULT_BAND  # rad
    transient: float = DEFAULT_TRANSIENT  # s

    def __post_init__(self) -> None:
        for name in ("t_final", "dt"):
            x = getattr(self, name)
            if not (isinstance(x, int | float) and math.isfinite(x) and x > 0):
                raise ConfigurationError(f"scenario {self.name!r}: {name} must be > 0 s; got {x!r}")
        if self.integrator not in INTEGRATORS:
            raise ConfigurationError(
                f"scenario {self.name!r}: integrator must be one of {INTEGRATORS}; got "
                f"{self.integrator!r}"
            )
        if self.control not in CONTROL_MODES:
            raise ConfigurationError(
                f"scenario {self.name!r}: control must be one of {CONTROL_MODES}; got "
                f"{self.control!r}"
            )
        for name in ("plant_mass_scale", "plant_friction_scale"):
            x = getattr(self, name)
            if not (math.isfinite(x) and x > 0):
                raise ConfigurationError(f"scenario {self.name!r}: {name} must be > 0; got {x!r}")
        if not (math.isfinite(self.plant_payload_mass) and self.plant_payload_mass >= 0):
            raise ConfigurationError(
                f"scenario {self.name!r}: plant_payload_mass must be >= 0 kg; got "
                f"{self.plant_payload_mass!r}"
            )
        if not (0 <= self.transient < self.t_final):
            raise ConfigurationError(
                f"scenario {self.name!r}: transient must lie in [0, t_final={self.t_final}) s; "
                f"got {self.transient!r}"
            )

    def plant(self, model: Any) -> Any:
        """Return the true robot: ``model`` perturbed as this scenario says (or ``model``)."""
        if (self.plant_mass_scale, self.plant_payload_mass, self.plant_friction_scale) == (
            1.0,
            0.0,
            1.0,
        ):
            return model
        return model.perturbed(
            mass_scale=self.plant_mass_scale,
            friction_scale=self.plant_friction_scale,
            payload_mass=self.plant_payload_mass,
        )

    def initial_state(self) -> tuple[Any, Any]:
        """(q0, v0) of the run: as given, or the reference at t = 0 for ``q0="reference"``."""
        if isinstance(self.q0, str):
            if self.q0 != "reference":
                raise ConfigurationError(
                    f"scenario {self.name!r}: q0 must be joint angles (rad), None or "
                    f"'reference'; got {self.q0!r}"
                )
            q_d, v_d, _ = as_trajectory(self.trajectory)(0.0)
            return np.asarray(q_d, dtype=float), np.asarray(v_d, dtype=float)
        return self.q0, self.v0

    def run(self, controller: Any, plant: Any, *, quiet: bool = True) -> Any:
        """Simulate ``controller`` on ``plant`` with this scenario's settings."""
        q0, v0 = self.initial_state()
        return simulate(
            plant,
            controller,
            self.trajectory,
            self.t_final,
            self.dt,
            integrator=self.integrator,
            control=self.control,
            control_dt=self.control_dt,
            q0=q0,
            v0=v0,
            disturbance=self.disturbance,
            noise=self.noise,
            progress=False if quiet else None,
            meta={"scenario": self.name},
        )

    def summary(self) -> dict[str, Any]:
        """JSON-ready description of the settings."""
        traj = self.trajectory
        return {
            "name": self.name,
            "description": self.description,
            "trajectory": f"{type(traj).__name__}(units={getattr(traj, 'units', 'rad')!r})",
            "t_final": self.t_final,
            "dt": self.dt,
            "integrator": self.integrator,
            "control": self.control,
            "control_dt": self.control_dt,
            "plant_mass_scale": self.plant_mass_scale,
            "plant_payload_mass": self.plant_payload_mass,
            "plant_friction_scale": self.plant_friction_scale,
            "friction_compensation": self.friction_compensation,
            "disturbance": repr(self.disturbance) if self.disturbance is not None else None,
            "noise": repr(self.noise) if self.noise is not None else None,
            "torque_limit": self.torque_limit,
            "band": self.band,
            "transient": self.transient,
        }


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "exact",
            "Exact model, pure tracking: the controller's model is the plant (friction "
            "compensated) and the arm starts on the reference (q_d(0), v_d(0)), so there is no "
            "start-up transient; a CTC tracks to rounding, PD + G shows its tracking error.",
            q0="reference",
        ),
        Scenario(
            "friction",
            "Friction not modelled: the plant has Table I friction, the controller "
            "does not compensate it.",
            friction_compensation=False,
        ),
        Scenario(
            "mass",
            "Mass mismatch: plant link masses and inertias +20 %, plus an unknown 2 kg "
            "payload at the wrist centre.",
            plant_mass_scale=1.2,
            plant_payload_mass=2.0,
        ),
        Scenario(
            "disturbance",
            "External disturbance: the exact-tracking scenario plus a step torque [8, 15, 3] N m "
            "from t = 3 s (the response to it alone).",
            q0="reference",
            disturbance=StepDisturbance([8.0, 15.0, 3.0], t_start=3.0),
        ),
        Scenario(
            "paper",
            "Our reading of the paper (Section IV): trajectory in degrees, arm at rest at "
            "q = 0, Table I friction in the plant and compensated by the CTC (eq. 2), "
            "classical Kp = 300, Kv = 35.",
        ),
        Scenario(
            "saturated",
            "The paper scenario with torques clipped at the URDF effort limits "
            "(97.6, 186.4, 89.4 N m).",
            torque_limit="urdf",
        ),
    )
}


def scenario_names() -> list[str]:
    """Names of the built-in scenarios."""
    return list(SCENARIOS)


def get_scenario(name: str | Scenario) -> Scenario:
    """Return a built-in scenario by name (a :class:`Scenario` passes through).

    Raises:
        ConfigurationError: unknown name (the message lists the known ones).

    """
    if isinstance(name, Scenario):
        return name
    if name not in SCENARIOS:
        raise ConfigurationError(f"unknown scenario {name!r}; expected one of {scenario_names()}")
    return SCENARIOS[name]
