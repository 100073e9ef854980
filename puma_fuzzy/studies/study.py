r"""The tuned study: whether gain scheduling (or sliding mode) beats well-tuned fixed gains.

On every arm of :data:`ARMS` (the Puma 600's first three joints; example-robot-data's UR5,
six joints), every family gets the same optimiser, budget and seeds, on the same conditions:

- **families**: fixed per-joint gains (Kp_i, Kv_i); the paper's fuzzy scheduler with per-joint
  K_min (allowed below the classical gains), shared ratios K_max/K_min >= 1, G1, G2 and the
  SN/SP peak; the analytic ramp schedule with the same gain parameters. Both scheduled
  families contain the fixed gains (ratios 1), so a schedule can only win by scheduling.
  Beside them the textbook robust alternative: sliding-mode CTC with a boundary layer
  (per-joint slope lam, switching gain k, layer width phi), which holds the classical CTC
  inside a wide layer.
- **condition sets**: ``nominal`` (the nominal plant, exact model, ideal measurement) and
  ``mismatch_noise`` (plants drawn with mass, inertia, friction and payload errors, an
  encoder, velocity by filtered differences, Gaussian position noise, a one-period delay).
  Both: the arm's reference (the paper's trajectory in degrees on the Puma) from rest with
  initial errors of both signs, a 1 kHz zero-order hold, torque saturation at the URDF limits.
- **cost**: :math:`\mathrm{ISE}/\mathrm{ISE}_0 + \lambda\,V/V_0` (V the torque variation rate,
  subscript 0 the paper's classical CTC on the same conditions) for several :math:`\lambda`;
  the Pareto fronts are the non-dominated trials of all :math:`\lambda`, also against the
  noise-induced torque on ``mismatch_noise``.
- **held out**: each family's winner at the middle :math:`\lambda`, tuned once per sampler
  (TPE and CMA-ES), on new plants (``held_out_plants``, another seed) x 2 new starts, or on
  the nominal plant from 2 x ``held_out_plants`` random starts, each on the tuning reference
  and on a second one, in longer runs; paired bootstrap intervals against the fixed gains
  tuned by the same sampler. A difference counts only when it holds for every sampler, and
  the verdict is "undecided" when the samplers' intervals do not overlap (:func:`outcome`).
- **convergence**: the best cost after each batch, per family and sampler.
- **sweep** (:data:`SWEEP`): the mismatch_noise winners re-run, one factor at a time, with
  encoders of 2^12..2^20 counts, more or less noise, other velocity filters and smaller or
  larger plant errors: where the best schedule starts to pay against tuned fixed gains.

:func:`run_study` returns a JSON-ready dict (every number) and writes the figures when given
a directory; ``puma-fuzzy study --out DIR`` is the command line (``--quick``: a small budget
for tests and a first look).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .._json import dumps as strict_json
from .._validation import positive_number, positive_time, whole_number
from ..errors import ConfigurationError
from .conditions import Conditions
from .cost import Cost
from .executors import WorkersLost
from .families import FixedGains, FuzzyFamily, Param, RampFamily, SlidingModeFamily
from .tune import evaluate, tune

__all__ = [
    "ARMS",
    "QUICK",
    "STANDARD",
    "SWEEP",
    "Arm",
    "StudySettings",
    "condition_sets",
    "outcome",
    "run_study",
    "samplers_agree",
    "sweep_conditions",
]


@dataclass(frozen=True)
class StudySettings:
    """Budget and conditions of the study (times in s, angles in deg where named so).

    Attributes:
        n_trials, batch_size: optimiser budget of each winner's run (the middle lambda, every
            sampler) per (arm, family, condition set).
        front_trials: budget of the other lambdas' runs (the fronts only); None: n_trials.
        lambdas: weights of the torque-variation term.
        samplers: optuna samplers; the first traces the fronts over every lambda, each tunes
            the middle lambda (the held-out winners), the same seed for every family.
        seed: seed of the samplers, the plants and the noise.
        t_final, held_out_t_final: run lengths of tuning and held-out runs.
        n_plants: plants drawn for ``mismatch_noise`` tuning.
        held_out_plants: plants drawn for ``mismatch_noise`` held out (x 2 starts x 2
            references); the nominal held-out set has 2 x held_out_plants random starts
            (x 2 references).
        dt: integrator step; control_dt: control period.
        counts_per_rev, velocity_cutoff, std_q, delay: the sensor of ``mismatch_noise``.
        arms: names of :data:`ARMS` run with the same protocol.
        sweep_plants: plants (x 2 starts) of each point of the sweep (0: no sweep).

    """

    n_trials: int = 480
    batch_size: int = 24
    front_trials: int | None = 96
    lambdas: tuple[float, ...] = (0.03, 0.3, 3.0)
    samplers: tuple[str, ...] = ("tpe", "cmaes")
    seed: int = 0
    t_final: float = 2.0
    held_out_t_final: float = 4.0
    n_plants: int = 4
    held_out_plants: int = 64
    dt: float = 1e-3
    control_dt: float = 1e-3
    counts_per_rev: int = 2**18
    velocity_cutoff: float = 200.0
    std_q: float = 2e-5
    delay: int = 1
    arms: tuple[str, ...] = ("puma", "ur5")
    sweep_plants: int = 8

    def __post_init__(self) -> None:
        from .tune import SAMPLERS

        for name in ("n_trials", "batch_size", "n_plants", "held_out_plants"):
            whole_number(name, getattr(self, name), 1)
        whole_number("sweep_plants", self.sweep_plants, 0)
        if self.front_trials is not None:
            whole_number("front_trials", self.front_trials, 1)
        for name in ("t_final", "held_out_t_final", "dt", "control_dt"):
            positive_time(name, getattr(self, name))
        positive_number("velocity_cutoff", self.velocity_cutoff, fix=" Hz")
        if not self.lambdas or not all(
            isinstance(x, (int, float)) and x >= 0 for x in self.lambdas
        ):
            raise ConfigurationError(
                f"lambdas must be one or more weights >= 0; got {self.lambdas!r}"
            )
        if not self.samplers or any(x not in SAMPLERS for x in self.samplers):
            raise ConfigurationError(
                f"samplers must be one or more of {SAMPLERS}; got {self.samplers!r}"
            )
        if (
            not self.arms
            or any(a not in ARMS for a in self.arms)
            or len(set(self.arms)) != len(self.arms)
        ):
            raise ConfigurationError(
                f"arms must be one or more distinct names of {sorted(ARMS)}; got {self.arms!r}"
            )


@dataclass(frozen=True)
class Arm:
    """An arm of the study: its model, references and initial errors (deg).

    Attributes:
        name: key in :data:`ARMS`; robot: ``"puma"`` or an example-robot-data name.
        trajectory: the tuning reference; held_out_trajectory: the second reference, run
            only held out (beside the first).
        errors_deg: the tuning starts, e0 = q_d(0) - q0 from rest (E, n).
        held_out_errors_deg: the held-out starts of the mismatch set (2, n).
        max_start_deg: bound of the nominal set's random held-out starts (uniform, per joint).
        payload_kg: the largest payload drawn at mismatch size 1.

    """

    name: str
    robot: str
    trajectory: Any
    held_out_trajectory: Any
    errors_deg: tuple[tuple[float, ...], ...]
    held_out_errors_deg: tuple[tuple[float, ...], ...]
    max_start_deg: float = 8.0
    payload_kg: float = 2.0

    def load(self) -> Any:
        """Return the arm's nominal model."""
        from ..model.puma import load_puma
        from ..model.robot import load_robot

        return load_puma() if self.robot == "puma" else load_robot(self.robot)


def _arms() -> dict[str, Arm]:
    from ..sim.trajectory import PaperTrajectory, SinusoidTrajectory

    h = float(np.pi / 2)
    ready = [0.0, -90.0, 90.0, -90.0, -90.0, 0.0]  # deg: the UR5 elbow-up "ready" pose
    return {
        "puma": Arm(
            "puma", "puma", PaperTrajectory(),
            SinusoidTrajectory([3.0, 2.0, 4.0], [[8.0, 5.0, 6.0], [4.0, 3.0, 4.0]], [1.5, 3.0],
                               [[0.0, 1.0, 2.0], [0.5, 0.0, 1.0]], units="deg"),
            ((3.0, 6.0, 9.0), (-3.0, -6.0, -9.0)),
            ((6.0, -3.0, 5.0), (-4.0, 8.0, -2.0)),
        ),
        "ur5": Arm(
            "ur5", "ur5",
            SinusoidTrajectory(ready, [[10.0, 8.0, 10.0, 12.0, 12.0, 12.0]] * 2, [1.0, 2.0],
                               [[0.0, h, 0.0, h, 0.0, h], [0.0, 0.0, h, 0.0, h, 0.0]],
                               units="deg"),
            SinusoidTrajectory(ready, [[12.0, 6.0, 8.0, 10.0, 14.0, 10.0], [5.0, 4.0, 5.0, 6.0,
                               6.0, 6.0]], [1.5, 3.0], [[1.0, 0.0, 2.0, 0.5, 1.5, 0.0],
                               [0.0, 1.0, 0.0, 1.0, 0.0, 1.0]], units="deg"),
            ((4.0, -3.0, 5.0, -4.0, 3.0, -5.0), (-4.0, 3.0, -5.0, 4.0, -3.0, 5.0)),
            ((6.0, -3.0, 5.0, -4.0, 8.0, -2.0), (-4.0, 8.0, -2.0, 6.0, -3.0, 5.0)),
        ),
    }  # fmt: skip


#: The arms of the study, by name: the Puma's first three joints and the UR5 (6 joints).
ARMS: dict[str, Arm] = _arms()

STANDARD = StudySettings()
QUICK = StudySettings(
    n_trials=16, batch_size=8, front_trials=None, lambdas=(0.1, 1.0), t_final=1.0,
    held_out_t_final=1.5, n_plants=2, held_out_plants=3, sweep_plants=1,
)  # fmt: skip

HELD_OUT_ERRORS_DEG = ARMS["puma"].held_out_errors_deg  # deg: starts not tuned on


def _families() -> list[Any]:
    pj = dict(per_joint=True)
    return [
        FixedGains(
            Kp=Param(50.0, 5000.0, log=True, **pj), Kv=Param(5.0, 200.0, log=True, **pj),
            name="fixed per joint",
        ),
        FuzzyFamily(
            Kp_min=Param(50.0, 5000.0, log=True, **pj), Kv_min=Param(5.0, 200.0, log=True, **pj),
            name="fuzzy (paper's system)",
        ),
        RampFamily(
            Kp_min=Param(50.0, 5000.0, log=True, **pj), Kv_min=Param(5.0, 200.0, log=True, **pj),
            name="ramp schedule",
        ),
        SlidingModeFamily(name="sliding mode"),
    ]  # fmt: skip


def _starts(family: Any) -> list[dict[str, float]]:
    """Return the family's first candidates: the paper's classical CTC, and its fuzzy schedule.

    Every family starts from the same classical CTC (Kp = 300, Kv = 35); the scheduled
    families hold it with K_max = K_min, and also start from the paper's schedule; the
    sliding-mode family holds it inside a wide layer (lam = 15, k/phi = 20, phi = 10 rad/s).
    """
    from ..control.scheduler import G1_DEFAULT, G2_DEFAULT, KP_BOUNDS_DEFAULT, KV_BOUNDS_DEFAULT

    if isinstance(family, FixedGains):
        return [{"Kp": 300.0, "Kv": 35.0}]
    if isinstance(family, SlidingModeFamily):  # the classical CTC inside a 10 rad/s layer
        from ..control.sliding_mode import SLIDING_MODE_PAPER_EQUIVALENT

        lam, k, phi = SLIDING_MODE_PAPER_EQUIVALENT
        return [{"lam": lam, "k": k, "phi": phi}]
    paper = {
        "Kp_min": KP_BOUNDS_DEFAULT[0],
        "Kp_ratio": KP_BOUNDS_DEFAULT[1] / KP_BOUNDS_DEFAULT[0],
        "Kv_min": KV_BOUNDS_DEFAULT[0],
        "Kv_ratio": KV_BOUNDS_DEFAULT[1] / KV_BOUNDS_DEFAULT[0],
        "G1": G1_DEFAULT,
        "G2": G2_DEFAULT,
    }
    if isinstance(family, FuzzyFamily):
        paper["peak"] = 0.5
    return [{**paper, "Kp_ratio": 1.0, "Kv_ratio": 1.0}, paper]


def _uncertainty(arm: Arm, size: float) -> Any:
    """Return the plant distribution at mismatch ``size`` (1: the study's; 0: the nominal plant).

    Mass scale N(1, 0.1 size) truncated to 1 +- 0.3 size, friction scale U(1 +- 0.3 size),
    payload U(0, payload_kg size).
    """
    from .uncertainty import PlantUncertainty, TruncatedNormal, Uniform

    if size == 0:
        return PlantUncertainty()
    w = 0.3 * size
    return PlantUncertainty(
        mass_scale=TruncatedNormal(1.0, 0.1 * size, 1.0 - w, 1.0 + w),
        friction_scale=Uniform(1.0 - w, 1.0 + w),
        payload_mass=Uniform(0.0, arm.payload_kg * size),
    )


def _sensor(s: StudySettings, seed: int, **change: Any) -> Any:
    """Return the sensor of ``mismatch_noise`` (``change``: its counts, cut-off or std_q)."""
    from ..sim.disturbances import MeasurementNoise
    from ..sim.measurement import Sensor

    p = {"counts_per_rev": s.counts_per_rev, "velocity_cutoff": s.velocity_cutoff,
         "std_q": s.std_q, **change}  # fmt: skip
    noise = MeasurementNoise(std_q=p["std_q"], seed=seed) if p["std_q"] > 0 else None
    return Sensor(counts_per_rev=p["counts_per_rev"], velocity="difference",
                  velocity_cutoff=p["velocity_cutoff"], delay=s.delay, noise=noise)  # fmt: skip


def _arm_of(nominal: Any, arm: Arm | str | None) -> Arm:
    if isinstance(arm, Arm):
        return arm
    if arm is None:
        arm = "puma" if int(nominal.nv) == 3 else getattr(nominal, "name", "")
    if arm not in ARMS:
        raise ConfigurationError(
            f"no study arm {arm!r} for a {int(nominal.nv)}-joint robot; the arms are "
            f"{sorted(ARMS)}: give arm= one of them or an Arm"
        )
    return ARMS[str(arm)]


def condition_sets(
    nominal: Any, s: StudySettings, arm: Arm | str | None = None
) -> dict[str, tuple[Conditions, tuple[Conditions, ...]]]:
    """Return (tuning, held-out) conditions of ``nominal`` and ``mismatch_noise``.

    The held-out conditions are one :class:`Conditions` per reference (the tuning one and
    the arm's second), the same plants and starts on each: ``mismatch_noise``
    held_out_plants new plants x 2 new starts; ``nominal`` 2 x held_out_plants random starts
    (uniform within +- max_start_deg per joint).
    """
    a = _arm_of(nominal, arm)
    loop: dict[str, Any] = {"control": "zoh", "control_dt": s.control_dt}
    n = int(nominal.nv)
    err = np.deg2rad(np.array(a.errors_deg))
    held_err = np.deg2rad(np.array(a.held_out_errors_deg))
    rng = np.random.default_rng(s.seed + 2000)
    starts = np.deg2rad(rng.uniform(-a.max_start_deg, a.max_start_deg, (2 * s.held_out_plants, n)))
    refs = (a.trajectory, a.held_out_trajectory)

    def held(ref: Any, i: int, **kw: Any) -> Conditions:
        return Conditions.make(nominal, trajectory=ref, t_final=s.held_out_t_final, dt=s.dt,
                               **kw, **loop)  # fmt: skip

    nominal_sets = (
        Conditions.make(nominal, trajectory=a.trajectory, t_final=s.t_final, dt=s.dt,
                        errors=err, label="nominal", **loop),
        tuple(held(ref, i, errors=starts, label=f"nominal, held out, reference {i + 1}")
              for i, ref in enumerate(refs)),
    )  # fmt: skip
    unc = _uncertainty(a, 1.0)
    mismatch_sets = (
        Conditions.make(nominal, trajectory=a.trajectory, uncertainty=unc, n_plants=s.n_plants,
                        seed=s.seed, t_final=s.t_final, dt=s.dt, errors=err,
                        sensor=_sensor(s, s.seed), label="mismatch_noise", **loop),
        tuple(held(ref, i, uncertainty=unc, n_plants=s.held_out_plants, seed=s.seed + 1000,
                   errors=held_err, sensor=_sensor(s, s.seed + 1000),
                   label=f"mismatch_noise, held out, reference {i + 1}")
              for i, ref in enumerate(refs)),
    )  # fmt: skip
    return {"nominal": nominal_sets, "mismatch_noise": mismatch_sets}


#: The sweep of where scheduling pays: one factor at a time around the mismatch_noise set.
SWEEP: dict[str, tuple[float, ...]] = {
    "counts_per_rev": tuple(float(2**b) for b in (12, 14, 16, 18, 20)),
    "std_q": (0.0, 1e-5, 2e-5, 5e-5, 1e-4),  # rad
    "velocity_cutoff": (25.0, 50.0, 100.0, 200.0, 400.0),  # Hz
    "mismatch": (0.0, 0.5, 1.0, 1.5, 2.0),  # x the study's plant spread
}


def sweep_conditions(nominal: Any, s: StudySettings, factor: str, value: float,
                     arm: Arm | str | None = None) -> Conditions:  # fmt: skip
    """Held-out conditions of one sweep point: ``sweep_plants`` new plants x 2 starts.

    ``factor`` is a key of :data:`SWEEP`; the others stay at the ``mismatch_noise`` values.
    """
    if factor not in SWEEP:
        raise ConfigurationError(f"factor must be one of {sorted(SWEEP)}; got {factor!r}")
    a = _arm_of(nominal, arm)
    size = float(value) if factor == "mismatch" else 1.0
    change: dict[str, Any] = {}
    if factor == "counts_per_rev":
        change["counts_per_rev"] = int(value)
    elif factor in ("std_q", "velocity_cutoff"):
        change[factor] = float(value)
    return Conditions.make(
        nominal, trajectory=a.trajectory, uncertainty=_uncertainty(a, size),
        n_plants=max(1, s.sweep_plants), seed=s.seed + 3000, t_final=s.held_out_t_final,
        dt=s.dt, errors=np.deg2rad(np.array(a.held_out_errors_deg)),
        sensor=_sensor(s, s.seed + 3000, **change), label=f"sweep {factor}={value:g}",
        control="zoh", control_dt=s.control_dt,
    )  # fmt: skip


def samplers_agree(by_sampler: dict[str, dict[str, Any]]) -> bool:
    """Tell whether the samplers' 95 % intervals of the held-out cost difference overlap."""
    pairs = [p["cost"] for p in by_sampler.values()]
    return not pairs or max(p["low"] for p in pairs) <= min(p["high"] for p in pairs)


def outcome(by_sampler: dict[str, dict[str, Any]]) -> str:
    """Return "better", "worse", "undecided" or "no consistent difference".

    From the paired held-out cost differences against tuned fixed gains, one per sampler:
    better (worse) when every sampler's 95 % interval lies below (above) zero, even if the
    samplers disagree on the size; "undecided" when they do not agree on the direction and
    their intervals do not overlap (the optimiser, not the family, decides the answer);
    otherwise "no consistent difference".
    """
    pairs = [p["cost"] for p in by_sampler.values()]
    if all(p["high"] < 0 for p in pairs):
        return "better"
    if all(p["low"] > 0 for p in pairs):
        return "worse"
    if not samplers_agree(by_sampler):
        return "undecided"
    return "no consistent difference"


def _verdict(name: str, by_sampler: dict[str, dict[str, Any]]) -> str:
    parts = []
    for sampler, pairs in by_sampler.items():
        p = pairs["cost"]
        pct, lo, hi = (100 * p[k] / p["base"] for k in ("mean", "low", "high"))
        parts.append(f"{sampler} {pct:+.1f} % [{lo:+.1f}, {hi:+.1f}]")
    word = outcome(by_sampler)
    if word in ("better", "worse") and not samplers_agree(by_sampler):
        word += " (the samplers disagree on the size: their intervals do not overlap)"
    return (
        f"{name}: held-out cost against tuned fixed gains (95 % interval) "
        f"{'; '.join(parts)}: {word}"
    )


def _best_so_far(trials: list[dict[str, Any]], batch: int) -> list[float]:
    """Best feasible cost after each batch of candidates (inf before the first feasible)."""
    vals = np.array([t["value"] if t["feasible"] else np.inf for t in trials], dtype=float)
    best = np.minimum.accumulate(vals)
    return [float(x) for x in best[batch - 1 :: batch]]


def _tune_set(
    robot: Any, cond: Conditions, held: tuple[Conditions, ...], s: StudySettings,
    progress: bool | None, say: Any, t_start: float,
) -> dict[str, Any]:  # fmt: skip
    """Tune every family on one condition set; its report entry."""
    from ..control.controllers import PAPER_KP, PAPER_KV
    from .tune import Evaluation

    ctrl_opts = {"torque_limit": "urdf"}
    classical = FixedGains(Kp=Param(1.0, 2.0), Kv=Param(1.0, 2.0), name="classical CTC")
    paper = {"Kp": PAPER_KP, "Kv": PAPER_KV}
    ref = evaluate(classical, robot, paper, cond, Cost({"ise": 1.0, "variation_rate": 0.0}),
                   ctrl_opts)  # fmt: skip
    scales = {k: float(ref.terms[k].mean()) for k in ("ise", "variation_rate")}
    middle = s.lambdas[len(s.lambdas) // 2]

    def cost(lam: float) -> Cost:
        return Cost({"ise": 1.0, "variation_rate": lam, "noise_torque": 0.0}, scales=scales)

    def held_out(fam: Any, params: Any) -> Evaluation:
        evals = [evaluate(fam, robot, params, h, cost(middle), ctrl_opts) for h in held]
        return Evaluation.concat(evals, label=held[0].label.rsplit(",", 1)[0])

    entry: dict[str, Any] = {
        "conditions": cond.describe(),
        "held_out_conditions": [h.describe() for h in held],
        "scales": scales,
        "middle_lambda": middle,
        "classical_held_out": held_out(classical, paper).to_dict(),
        # the paper's fuzzy CTC as published (untuned), on the same held-out runs
        "paper_fuzzy_held_out": held_out(FuzzyFamily(), _starts(FuzzyFamily())[1]).to_dict(),
        "families": {},
        "held_out": {},
        "convergence": {},
    }
    held_evals: dict[str, dict[str, Any]] = {sampler: {} for sampler in s.samplers}
    winners: dict[str, dict[str, Any]] = {sampler: {} for sampler in s.samplers}
    for fam in _families():
        runs = []
        # the fronts: every lambda with the first sampler; the winners: the middle lambda
        # with every sampler (two optimisers must agree before a difference counts)
        plan = [(lam, s.samplers[0]) for lam in s.lambdas]
        plan += [(middle, smp) for smp in s.samplers[1:]]
        for lam, sampler in plan:
            res = tune(
                fam,
                robot,
                cond,
                cost(lam),
                n_trials=s.n_trials if lam == middle or s.front_trials is None else s.front_trials,
                batch_size=s.batch_size,
                sampler=sampler,
                seed=s.seed,
                controller_options=ctrl_opts,
                progress=progress,
                initial=_starts(fam),
            )
            if lam == middle:
                res = replace(res, held_out=held_out(fam, res.best_params))
                held_evals[sampler][fam.name] = res.held_out
                winners[sampler][fam.name] = res.best_params
                entry["convergence"].setdefault(fam.name, {})[sampler] = _best_so_far(
                    res.to_dict()["trials"], s.batch_size
                )
            say(f"  {fam.name:24s} {sampler:6s} lambda={lam:<6g} best {res.best_value:.4g}"
                f" ({time.perf_counter() - t_start:.0f} s)")  # fmt: skip
            runs.append({"lambda": lam, "sampler": sampler, **res.to_dict()})
        trials = [t for r in runs for t in r["trials"]]
        entry["families"][fam.name] = {
            "runs": runs,
            "front_variation": _front(trials, "ise", "variation_rate"),
            "front_noise": _front(trials, "ise", "noise_torque"),
        }
    terms = ("cost", "ise", "variation_rate", "noise_torque")
    entry["paired_vs_fixed"] = {}
    entry["paired_samplers"] = {}
    for sampler, evals in held_evals.items():
        entry["held_out"][sampler] = {k: v.to_dict() for k, v in evals.items()}
        names = list(evals)
        for k in names[1:]:
            pairs = {t: evals[k].paired(evals[names[0]], t, seed=s.seed) for t in terms}
            entry["paired_vs_fixed"].setdefault(k, {})[sampler] = pairs
    if len(s.samplers) > 1:  # the two optimisers' winners of each family, head to head
        a, b = s.samplers[0], s.samplers[1]
        for k in held_evals[a]:
            entry["paired_samplers"][k] = held_evals[a][k].paired(held_evals[b][k], seed=s.seed)
    entry["_winners"] = winners  # for the sweep; removed from the report
    return entry


def _sweep(robot: Any, arm: Arm, entry: dict[str, Any], s: StudySettings, say: Any,
           t_start: float) -> dict[str, Any]:  # fmt: skip
    """Held-out difference of the best schedule and of sliding mode to tuned fixed gains.

    The mismatch_noise winners (no retuning) at each point of :data:`SWEEP`, one factor at a
    time; the best schedule is the scheduled family and sampler of the lowest held-out cost.
    """
    winners = entry["_winners"]
    sampler = s.samplers[0]
    scheduled = [f.name for f in _families() if isinstance(f, (FuzzyFamily, RampFamily))]
    best = min(
        ((smp, fam) for smp in s.samplers for fam in scheduled),
        key=lambda x: entry["held_out"][x[0]][x[1]]["cost_mean"],
    )
    fams = {f.name: f for f in _families()}
    fixed_name = next(f.name for f in _families() if isinstance(f, FixedGains))
    smc_name = next(f.name for f in _families() if isinstance(f, SlidingModeFamily))
    cost = Cost({"ise": 1.0, "variation_rate": entry["middle_lambda"], "noise_torque": 0.0},
                scales=entry["scales"])  # fmt: skip
    opts = {"torque_limit": "urdf"}
    out: dict[str, Any] = {"best_schedule": {"family": best[1], "sampler": best[0]},
                           "sliding_mode_sampler": sampler, "factors": {}}  # fmt: skip
    for factor, values in SWEEP.items():
        points = []
        for value in values:
            cond = sweep_conditions(robot, s, factor, value, arm)
            ev = {
                "fixed_best": evaluate(fams[fixed_name], robot, winners[best[0]][fixed_name],
                                       cond, cost, opts),
                "schedule": evaluate(fams[best[1]], robot, winners[best[0]][best[1]], cond,
                                     cost, opts),
                "fixed": evaluate(fams[fixed_name], robot, winners[sampler][fixed_name], cond,
                                  cost, opts),
                "sliding_mode": evaluate(fams[smc_name], robot, winners[sampler][smc_name],
                                         cond, cost, opts),
            }  # fmt: skip
            points.append({
                "value": value,
                "schedule_vs_fixed": ev["schedule"].paired(ev["fixed_best"], seed=s.seed),
                "sliding_mode_vs_fixed": ev["sliding_mode"].paired(ev["fixed"], seed=s.seed),
                "fixed_cost": float(ev["fixed_best"].cost.mean()),
            })  # fmt: skip
        out["factors"][factor] = points
        say(f"  sweep {factor} ({time.perf_counter() - t_start:.0f} s)")
    return out


def run_study(
    settings: StudySettings = STANDARD,
    out: str | Path | None = None,
    *,
    nominal: Any = None,
    progress: bool | None = None,
    log: Any = None,
) -> dict[str, Any]:
    """Run the study; write ``study.json`` and the PNG figures to ``out`` when given.

    Returns the JSON-ready report: settings; per arm (``report["arms"][name]``) and condition
    set the classical CTC's held-out evaluation, per family every tuning run (every trial),
    the Pareto fronts, the convergence (best cost after each batch, per family and sampler),
    the held-out evaluations of the winners per sampler, paired comparisons against the fixed
    gains and between the samplers' winners; the sweep of where scheduling pays; the
    verdicts. ``nominal`` replaces the first arm's model (a 3-joint Puma variant, say).
    ``log(msg)`` receives one line per tuning run. Ctrl-C (or workers of an executor lost:
    ``WorkersLost``) writes the finished condition sets to ``study.partial.json`` in ``out``
    and re-raises.
    """
    if not isinstance(settings, StudySettings):
        raise ConfigurationError(f"settings must be a StudySettings; got {settings!r}")
    say = log if log is not None else (lambda *a: None)
    out_dir = None if out is None else Path(out)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    report: dict[str, Any] = {"settings": vars(settings).copy(), "arms": {}, "verdicts": []}
    for key in ("lambdas", "samplers", "arms"):
        report["settings"][key] = list(getattr(settings, key))
    try:
        for i, arm_name in enumerate(settings.arms):
            arm = ARMS[arm_name]
            robot = nominal if (i == 0 and nominal is not None) else arm.load()
            arm_report: dict[str, Any] = {"robot": getattr(robot, "name", arm.robot),
                                          "n_joints": int(robot.nv), "sets": {}}  # fmt: skip
            report["arms"][arm_name] = arm_report
            for set_name, (cond, held) in condition_sets(robot, settings, arm).items():
                n_held = sum(h.n_conditions for h in held)
                say(f"[{arm_name} {set_name}] {cond.n_conditions} tuning conditions, "
                    f"{n_held} held out")  # fmt: skip
                entry = _tune_set(robot, cond, held, settings, progress, say, t_start)
                if set_name == "mismatch_noise" and settings.sweep_plants > 0:
                    arm_report["sweep"] = _sweep(robot, arm, entry, settings, say, t_start)
                entry.pop("_winners")
                arm_report["sets"][set_name] = entry
                for fam, by_sampler in entry["paired_vs_fixed"].items():
                    report["verdicts"].append(
                        f"[{arm_name} {set_name}] " + _verdict(fam, by_sampler)
                    )
    except (KeyboardInterrupt, WorkersLost):  # Ctrl-C or dead workers
        if out_dir is not None:  # the finished condition sets are kept
            from .._files import atomic_write_text

            for arm_report in report["arms"].values():
                for entry in arm_report["sets"].values():
                    entry.pop("_winners", None)
            report["interrupted"] = True
            text = strict_json(report, indent=1, default=_json)
            atomic_write_text(out_dir / "study.partial.json", text)
        raise
    report["seconds"] = time.perf_counter() - t_start
    report["verdict"] = _plain_verdict(report)
    if out_dir is not None:
        from .._files import atomic_write_text

        atomic_write_text(out_dir / "study.json", strict_json(report, indent=1, default=_json))
        from ..viz.study_plots import write_study_figures

        report["figures"] = [str(p) for p in write_study_figures(report, out_dir)]
    return report


def _front(trials: list[dict[str, Any]], x: str, y: str) -> list[dict[str, float]]:
    pts = sorted(((t["terms"][x], t["terms"][y]) for t in trials if t["feasible"]), key=lambda p: p)
    front, best = [], np.inf
    for a, b in pts:
        if b < best:
            front.append({x: a, y: b})
            best = b
    return front


def _plain_verdict(report: dict[str, Any]) -> str:
    """Say in one paragraph whether a family beat tuned fixed gains on held-out conditions."""
    groups: dict[str, list[str]] = {
        "better": [], "worse": [], "undecided": [], "no consistent difference": []
    }  # fmt: skip
    for arm, arm_report in report["arms"].items():
        for set_name, entry in arm_report["sets"].items():
            for fam, by_sampler in entry["paired_vs_fixed"].items():
                pct = ", ".join(
                    f"{100 * p['cost']['relative']:+.1f} %" for p in by_sampler.values()
                )
                groups[outcome(by_sampler)].append(f"{fam} on {arm} {set_name} ({pct})")
    words = {
        "undecided": "Undecided (the optimisers' winners disagree beyond their 95 % intervals)",
        "better": "Better than tuned fixed gains with every optimiser",
        "worse": "Worse than tuned fixed gains with every optimiser",
        "no consistent difference": "No difference from tuned fixed gains that holds for "
        "every optimiser",
    }
    return ". ".join(f"{words[k]}: {'; '.join(v)}" for k, v in groups.items() if v) + "."


def _json(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return repr(x)
