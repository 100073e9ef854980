r"""The conditions a controller is judged on: C closed-loop runs, each one row of a batch.

Condition j is a plant (nominal or drawn from a
:class:`~puma_fuzzy.studies.uncertainty.PlantUncertainty`), an initial error
:math:`e_0 = q_d(0) - q_0` from rest (both signs by default), and the loop shared by all
conditions:
reference, duration, step, control rate, measurement (noise, encoder, velocity estimate,
delay), saturation, disturbance. K candidates x C conditions run as K C rows of one
:func:`~puma_fuzzy.simulate_batch`; condition j gets the same noise stream for every
candidate (common random numbers), so differences between candidates are paired.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .._validation import positive_time, whole_number
from ..errors import ConfigurationError
from ..sim.measurement import Sensor
from ..sim.trajectory import PaperTrajectory, as_trajectory

__all__ = ["Conditions", "PAPER_ERROR_DEG"]

PAPER_ERROR_DEG = (3.0, 6.0, 9.0)  # deg: the paper's start, q = 0 against q_d(0) = [3, 6, 9] deg


@dataclass(frozen=True, eq=False)
class Conditions:
    """C runs: plant j from ``plants[j]``, initial state ``q0[j]``, ``v0[j]``; one loop for all.

    Build with :meth:`make`. Attributes (SI units):
        plants: C :class:`~puma_fuzzy.model.robot.Robot` plants.
        q0, v0: (C, n) initial positions (rad) and velocities (rad/s).
        trajectory: the reference (shared).
        t_final, dt: duration and integrator step (s).
        loop: further :func:`~puma_fuzzy.simulate_batch` settings shared by every run
            (integrator, control, control_dt, sensor, noise, disturbance, band, transient).
        label: a name for reports.

    """

    plants: tuple[Any, ...]
    q0: np.ndarray
    v0: np.ndarray
    trajectory: Any
    t_final: float
    dt: float
    loop: dict[str, Any] = field(default_factory=dict)
    label: str = "conditions"

    @classmethod
    def make(
        cls,
        nominal: Any,
        *,
        uncertainty: Any = None,
        n_plants: int = 1,
        seed: int | None = 0,
        errors: Any = None,
        trajectory: Any = None,
        t_final: float = 2.0,
        dt: float = 1e-3,
        label: str = "conditions",
        **loop: Any,
    ) -> Conditions:
        """Build conditions: ``n_plants`` plants x the initial ``errors``.

        Args:
            nominal: the nominal :class:`~puma_fuzzy.model.robot.Robot` (the controller's
                model).
            uncertainty: a PlantUncertainty to draw the plants from (seeded by ``seed``), or
                None for ``n_plants`` copies of the nominal plant.
            n_plants: number of plants.
            seed: seed of the plant draw and of the noise streams (``loop["noise"]`` keeps its
                own seed).
            errors: initial errors e0 = q_d(0) - q0 in rad, (E, n); default the paper's
                +-[3, 6, 9] deg (both signs) for a 3-joint arm, else +-3 deg on every joint.
            trajectory: reference (default the paper's, in degrees).
            t_final: duration (s).
            dt: integrator step (s).
            label: name for reports.
            **loop: settings for :func:`~puma_fuzzy.simulate_batch` shared by all runs.

        Raises:
            ConfigurationError: bad counts, shapes or settings.

        """
        n_plants = whole_number("n_plants", n_plants, 1)
        t_final = positive_time("t_final", t_final)
        dt = positive_time("dt", dt)
        n = int(nominal.nv)
        if trajectory is None and n != 3:
            raise ConfigurationError(
                f"the default reference is the paper's 3-joint trajectory but this arm has {n} "
                f"joints; give trajectory=, e.g. pf.QuinticTrajectory(q_start, q_end, duration) "
                f"with {n} joints"
            )
        traj = as_trajectory(PaperTrajectory() if trajectory is None else trajectory, n)
        m = getattr(traj, "n_joints", n)
        if int(m) != n:
            raise ConfigurationError(
                f"trajectory has {m} joints but the arm has {n}; give a reference of {n} joints"
            )
        if errors is None:
            e = np.deg2rad(PAPER_ERROR_DEG) if n == 3 else np.full(n, np.deg2rad(3.0))
            errors = np.stack([e, -e])
        E = np.atleast_2d(np.asarray(errors, dtype=np.float64))
        if E.ndim != 2 or E.shape[1] != n or not np.isfinite(E).all():
            raise ConfigurationError(
                f"errors must be finite initial errors (E, {n}) in rad; got {np.shape(errors)}"
            )
        if uncertainty is None:
            plants = [nominal] * int(n_plants)
        else:
            table = uncertainty.sample(
                int(n_plants), seed, n_bodies=nominal.model.njoints - 1, n_joints=n
            )
            plants = uncertainty.plants(nominal, table)
        if not E.any():
            _check_something_to_do(traj, t_final, dt, n)
        qd0 = np.asarray(traj(np.array([0.0]))[0])[0]
        rows = [(p, qd0 - e) for p in plants for e in E]
        sensor = loop.get("sensor")
        if sensor is not None and not isinstance(sensor, Sensor):
            raise ConfigurationError(
                f"sensor must be a puma_fuzzy.Sensor(counts_per_rev=, velocity=, "
                f"velocity_cutoff=, noise=, delay=) or None; got {sensor!r}"
            )
        for key in ("q0", "v0", "controller_model", "log_every", "workers", "on_divergence"):
            if key in loop:
                raise ConfigurationError(
                    f"{key} is set by the tuner, not by the conditions; remove it"
                )
        return cls(
            plants=tuple(p for p, _ in rows),
            q0=np.array([q for _, q in rows]),
            v0=np.zeros((len(rows), n)),  # at rest, as in the paper
            trajectory=traj,
            t_final=float(t_final),
            dt=float(dt),
            loop=dict(loop),
            label=str(label),
        )

    @property
    def n_conditions(self) -> int:
        """C."""
        return len(self.plants)

    def with_loop(self, **changes: Any) -> Conditions:
        """Return a copy with some loop settings changed (None removes a setting)."""
        loop = {**self.loop, **changes}
        return replace(self, loop={k: v for k, v in loop.items() if v is not None})

    def ideal_measurement(self) -> Conditions:
        """Return the same runs with an ideal measurement (no noise, no encoder, true velocity).

        The loop's timing is kept (control rate, computation delay): the difference to these
        runs is what the measurement costs.
        """
        loop = dict(self.loop)
        loop.pop("noise", None)
        sensor = loop.pop("sensor", None)
        if sensor is not None and sensor.delay:
            loop["sensor"] = Sensor(delay=sensor.delay)
        return replace(self, loop=loop)

    @property
    def measured(self) -> bool:
        """Whether the measurement is not ideal (noise, encoder or estimated velocity)."""
        if self.loop.get("noise") is not None:
            return True
        s = self.loop.get("sensor")
        if s is None:
            return False
        return bool(
            s.noise is not None
            or s.counts_per_rev is not None
            or s.velocity != "sensor"
            or s.velocity_cutoff is not None
        )

    def rows(self, K: int) -> dict[str, Any]:
        """Batch arguments of K candidates x C conditions (row k C + j: candidate k, cond. j)."""
        C = self.n_conditions
        out: dict[str, Any] = {
            "plants": list(self.plants) * K,
            "q0": np.tile(self.q0, (K, 1)),
            "v0": np.tile(self.v0, (K, 1)),
        }
        loop = dict(self.loop)
        noise = loop.pop("noise", None)
        sensor = loop.get("sensor")
        if sensor is not None and getattr(sensor, "noise", None) is not None:
            if noise is not None:
                raise ConfigurationError(
                    "measurement noise given twice, as noise= and as sensor.noise; give it once"
                )
            noise = sensor.noise  # per-condition streams below, the sensor without its noise
            loop["sensor"] = replace(sensor, noise=None)
        if noise is not None:
            if isinstance(noise, Sequence):
                if len(noise) != C:
                    raise ConfigurationError(
                        f"noise has {len(noise)} entries but there are C={C} conditions"
                    )
                streams = list(noise)
            else:  # condition j: the stream plant j would get, the same for every candidate
                streams = [noise.for_plant(j) for j in range(C)]
            out["noise"] = streams * K
        out.update(loop)
        return out

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary of the conditions."""
        loop = {
            k: (v if isinstance(v, (int, float, str)) else repr(v)) for k, v in self.loop.items()
        }
        return {
            "label": self.label,
            "n_conditions": self.n_conditions,
            "t_final": self.t_final,
            "dt": self.dt,
            "q0_deg": np.rad2deg(self.q0).round(6).tolist(),
            "loop": loop,
        }


def _check_something_to_do(traj: Any, t_final: float, dt: float, n: int) -> None:
    """Refuse zero initial errors on a reference that holds still: every run is idle.

    Each run would then stay at rest with zero error and zero torque, and a cost relative
    to a baseline (ISE / ISE_0) divides by zero later, far from the cause.
    """
    t = np.arange(int(round(t_final / dt)) + 1) * dt
    q_d, v_d, a_d = (np.asarray(x) for x in traj(t))
    if np.ptp(q_d, axis=0).max() == 0.0 and not v_d.any() and not a_d.any():
        raise ConfigurationError(
            f"errors are all zero and the reference holds still: every run would stay at "
            f"rest with zero error, so there is nothing to tune (a cost relative to a "
            f"baseline divides by zero); give non-zero initial errors in rad, e.g. "
            f"errors=np.deg2rad([[3.0] * {n}]), or a moving reference"
        )
