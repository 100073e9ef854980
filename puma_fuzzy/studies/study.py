r"""The tuned study: whether fuzzy gain scheduling beats well-tuned fixed gains on the Puma 600.

Every family gets the same optimiser, budget and seeds, on the same conditions:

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
  Both: the paper's trajectory in degrees from rest with initial errors of both signs, a
  1 kHz zero-order hold, torque saturation at the URDF limits.
- **cost**: :math:`\mathrm{ISE}/\mathrm{ISE}_0 + \lambda\,V/V_0` (V the torque variation rate,
  subscript 0 the paper's classical CTC on the same conditions) for several :math:`\lambda`;
  the Pareto fronts are the non-dominated trials of all :math:`\lambda`, also against the
  noise-induced torque on ``mismatch_noise``.
- **held out**: each family's winner at the middle :math:`\lambda`, tuned once per sampler
  (TPE and CMA-ES), on new plants (another seed), other initial errors and a longer run;
  paired bootstrap intervals against the fixed gains tuned by the same sampler. A difference
  counts only when it holds for every sampler (:func:`outcome`): the optimisers' own spread
  is as large as the differences between families on these flat landscapes.

:func:`run_study` returns a JSON-ready dict (every number) and writes the figures when given
a directory; ``puma-fuzzy study --out DIR`` is the command line (``--quick``: a small budget
for tests and a first look).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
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

__all__ = ["QUICK", "STANDARD", "StudySettings", "condition_sets", "outcome", "run_study"]


@dataclass(frozen=True)
class StudySettings:
    """Budget and conditions of the study (times in s, angles in deg where named so).

    Attributes:
        n_trials, batch_size: optimiser budget per (family, condition set, lambda).
        lambdas: weights of the torque-variation term.
        samplers: optuna samplers; the first traces the fronts over every lambda, each tunes
            the middle lambda (the held-out winners), the same seed for every family.
        seed: seed of the samplers, the plants and the noise.
        t_final, held_out_t_final: run lengths of tuning and held-out runs.
        n_plants, held_out_plants: plants drawn for ``mismatch_noise`` (tuning, held out).
        dt: integrator step; control_dt: control period.
        counts_per_rev, velocity_cutoff, std_q, delay: the sensor of ``mismatch_noise``.

    """

    n_trials: int = 192
    batch_size: int = 24
    lambdas: tuple[float, ...] = (0.03, 0.3, 3.0)
    samplers: tuple[str, ...] = ("tpe", "cmaes")
    seed: int = 0
    t_final: float = 2.0
    held_out_t_final: float = 4.0
    n_plants: int = 4
    held_out_plants: int = 8
    dt: float = 1e-3
    control_dt: float = 1e-3
    counts_per_rev: int = 2**18
    velocity_cutoff: float = 200.0
    std_q: float = 2e-5
    delay: int = 1

    def __post_init__(self) -> None:
        from .tune import SAMPLERS

        for name in ("n_trials", "batch_size", "n_plants", "held_out_plants"):
            whole_number(name, getattr(self, name), 1)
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


STANDARD = StudySettings()
QUICK = StudySettings(
    n_trials=16, batch_size=8, lambdas=(0.1, 1.0), t_final=1.0, held_out_t_final=1.5,
    n_plants=2, held_out_plants=3,
)  # fmt: skip

HELD_OUT_ERRORS_DEG = ((6.0, -3.0, 5.0), (-4.0, 8.0, -2.0))  # deg: starts not tuned on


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


def condition_sets(nominal: Any, s: StudySettings) -> dict[str, tuple[Conditions, Conditions]]:
    """Return the (tuning, held-out) conditions of ``nominal`` and ``mismatch_noise``."""
    from ..sim.disturbances import MeasurementNoise
    from ..sim.measurement import Sensor
    from .uncertainty import PlantUncertainty, TruncatedNormal, Uniform

    loop: dict[str, Any] = {"control": "zoh", "control_dt": s.control_dt}
    held_err = np.deg2rad(np.array(HELD_OUT_ERRORS_DEG))
    if held_err.shape[1] != int(nominal.nv):
        held_err = None
    nominal_sets = (
        Conditions.make(nominal, t_final=s.t_final, dt=s.dt, label="nominal", **loop),
        Conditions.make(nominal, t_final=s.held_out_t_final, dt=s.dt, errors=held_err,
                        label="nominal, held out", **loop),
    )  # fmt: skip
    unc = PlantUncertainty(
        mass_scale=TruncatedNormal(1.0, 0.1, 0.7, 1.3),
        friction_scale=Uniform(0.7, 1.3),
        payload_mass=Uniform(0.0, 2.0),
    )

    def sensor(seed: int) -> Sensor:
        return Sensor(
            counts_per_rev=s.counts_per_rev, velocity="difference",
            velocity_cutoff=s.velocity_cutoff, delay=s.delay,
            noise=MeasurementNoise(std_q=s.std_q, seed=seed),
        )  # fmt: skip

    mismatch_sets = (
        Conditions.make(nominal, uncertainty=unc, n_plants=s.n_plants, seed=s.seed,
                        t_final=s.t_final, dt=s.dt, sensor=sensor(s.seed),
                        label="mismatch_noise", **loop),
        Conditions.make(nominal, uncertainty=unc, n_plants=s.held_out_plants, seed=s.seed + 1000,
                        t_final=s.held_out_t_final, dt=s.dt, errors=held_err,
                        sensor=sensor(s.seed + 1000), label="mismatch_noise, held out", **loop),
    )  # fmt: skip
    return {"nominal": nominal_sets, "mismatch_noise": mismatch_sets}


def outcome(by_sampler: dict[str, dict[str, Any]]) -> str:
    """Return "better", "worse" or "no consistent difference" from the held-out cost pairs.

    A schedule is better (worse) than tuned fixed gains only when, for every sampler, the
    95 % interval of its paired held-out cost difference lies below (above) zero.
    """
    pairs = [p["cost"] for p in by_sampler.values()]
    if all(p["high"] < 0 for p in pairs):
        return "better"
    if all(p["low"] > 0 for p in pairs):
        return "worse"
    return "no consistent difference"


def _verdict(name: str, by_sampler: dict[str, dict[str, Any]]) -> str:
    parts = []
    for sampler, pairs in by_sampler.items():
        p = pairs["cost"]
        pct, lo, hi = (100 * p[k] / p["base"] for k in ("mean", "low", "high"))
        parts.append(f"{sampler} {pct:+.1f} % [{lo:+.1f}, {hi:+.1f}]")
    return (
        f"{name}: held-out cost against tuned fixed gains (95 % interval) "
        f"{'; '.join(parts)}: {outcome(by_sampler)}"
    )


def _tune_set(
    robot: Any, cond: Conditions, held: Conditions, s: StudySettings, progress: bool | None,
    say: Any, t_start: float,
) -> dict[str, Any]:  # fmt: skip
    """Tune every family on one condition set; its report entry."""
    from ..control.controllers import PAPER_KP, PAPER_KV

    ctrl_opts = {"torque_limit": "urdf"}
    classical = FixedGains(Kp=Param(1.0, 2.0), Kv=Param(1.0, 2.0), name="classical CTC")
    paper = {"Kp": PAPER_KP, "Kv": PAPER_KV}
    ref = evaluate(classical, robot, paper, cond, Cost({"ise": 1.0, "variation_rate": 0.0}),
                   ctrl_opts)  # fmt: skip
    scales = {k: float(ref.terms[k].mean()) for k in ("ise", "variation_rate")}
    middle = s.lambdas[len(s.lambdas) // 2]

    def cost(lam: float) -> Cost:
        return Cost({"ise": 1.0, "variation_rate": lam, "noise_torque": 0.0}, scales=scales)

    entry: dict[str, Any] = {
        "conditions": cond.describe(),
        "held_out_conditions": held.describe(),
        "scales": scales,
        "middle_lambda": middle,
        "classical_held_out": evaluate(
            classical, robot, paper, held, cost(middle), ctrl_opts
        ).to_dict(),
        # the paper's fuzzy CTC as published (untuned), on the same held-out runs
        "paper_fuzzy_held_out": evaluate(
            FuzzyFamily(), robot, _starts(FuzzyFamily())[1], held, cost(middle), ctrl_opts
        ).to_dict(),
        "families": {},
        "held_out": {},
    }
    held_evals: dict[str, dict[str, Any]] = {sampler: {} for sampler in s.samplers}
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
                n_trials=s.n_trials,
                batch_size=s.batch_size,
                sampler=sampler,
                seed=s.seed,
                held_out=held if lam == middle else None,
                controller_options=ctrl_opts,
                progress=progress,
                initial=_starts(fam),
            )
            say(f"  {fam.name:24s} {sampler:6s} lambda={lam:<6g} best {res.best_value:.4g}"
                f" ({time.perf_counter() - t_start:.0f} s)")  # fmt: skip
            runs.append({"lambda": lam, "sampler": sampler, **res.to_dict()})
            if res.held_out is not None:
                held_evals[sampler][fam.name] = res.held_out
        trials = [t for r in runs for t in r["trials"]]
        entry["families"][fam.name] = {
            "runs": runs,
            "front_variation": _front(trials, "ise", "variation_rate"),
            "front_noise": _front(trials, "ise", "noise_torque"),
        }
    terms = ("cost", "ise", "variation_rate", "noise_torque")
    entry["paired_vs_fixed"] = {}
    for sampler, evals in held_evals.items():
        entry["held_out"][sampler] = {k: v.to_dict() for k, v in evals.items()}
        names = list(evals)
        for k in names[1:]:
            pairs = {t: evals[k].paired(evals[names[0]], t, seed=s.seed) for t in terms}
            entry["paired_vs_fixed"].setdefault(k, {})[sampler] = pairs
    return entry


def run_study(
    settings: StudySettings = STANDARD,
    out: str | Path | None = None,
    *,
    nominal: Any = None,
    progress: bool | None = None,
    log: Any = None,
) -> dict[str, Any]:
    """Run the study; write ``study.json`` and the PNG figures to ``out`` when given.

    Returns the JSON-ready report: settings; per condition set the classical CTC's held-out
    evaluation, per family every tuning run (every trial), the Pareto fronts, the held-out
    evaluations of the winners per sampler, paired comparisons against the fixed gains;
    the verdicts. ``log(msg)`` receives one line per tuning run. Ctrl-C (or workers of an
    executor lost: ``WorkersLost``) writes the finished condition sets to
    ``study.partial.json`` in ``out`` and re-raises.
    """
    from ..model.puma import load_puma

    if not isinstance(settings, StudySettings):
        raise ConfigurationError(f"settings must be a StudySettings; got {settings!r}")
    say = log if log is not None else (lambda *a: None)
    out_dir = None if out is None else Path(out)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    robot = load_puma() if nominal is None else nominal
    t_start = time.perf_counter()
    report: dict[str, Any] = {"settings": vars(settings).copy(), "sets": {}, "verdicts": []}
    report["settings"]["lambdas"] = list(settings.lambdas)
    report["settings"]["samplers"] = list(settings.samplers)
    try:
        for set_name, (cond, held) in condition_sets(robot, settings).items():
            say(f"[{set_name}] {cond.n_conditions} tuning conditions, {held.n_conditions} held out")
            entry = _tune_set(robot, cond, held, settings, progress, say, t_start)
            report["sets"][set_name] = entry
            for fam, by_sampler in entry["paired_vs_fixed"].items():
                report["verdicts"].append(f"[{set_name}] " + _verdict(fam, by_sampler))
    except (KeyboardInterrupt, WorkersLost):  # Ctrl-C or dead workers
        if out_dir is not None:  # the finished condition sets are kept
            from .._files import atomic_write_text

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
    """Say in one paragraph whether a schedule beat tuned fixed gains on held-out conditions."""
    groups: dict[str, list[str]] = {"better": [], "worse": [], "no consistent difference": []}
    for set_name, entry in report["sets"].items():
        for fam, by_sampler in entry["paired_vs_fixed"].items():
            pct = ", ".join(f"{100 * p['cost']['relative']:+.1f} %" for p in by_sampler.values())
            groups[outcome(by_sampler)].append(f"{fam} on {set_name} ({pct})")
    words = {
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
