"""An honest comparison: every controller on every scenario, plus equal-peak-torque baselines.

Controllers (keys of :data:`CONTROLLERS`):

- ``ctc``: classical CTC, the paper's Kp = 300, Kv = 35.
- ``fuzzy``: fuzzy CTC (``paper_scheduler``); its gains never fall below the classical ones.
- ``ctc_max``: fixed-gain CTC at the fuzzy scheduler's MAXIMUM gains.
- ``pd_g``: PD + gravity compensation, gains = CTC gains times diag M(0).
- ``ctc_equal_peak`` (added by :func:`compare` when ``equal_peak=True``): fixed-gain CTC with
  the classical damping ratio on every joint, Kp_j = 300 s_j^2, Kv_j = 35 s_j, its per-joint
  scales s_j found (:func:`equal_peak_gains`) so that its peak torque matches the fuzzy CTC's
  on EVERY joint to 0.1 %; when that is impossible the fit says "not matched" and the
  verdicts leave the baseline out.

If the fuzzy CTC settles sooner than ``ctc`` but not sooner than ``ctc_max`` or
``ctc_equal_peak``, its advantage comes from higher gains, and :meth:`Comparison.verdicts`
says so in plain words.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._files import atomic_write, atomic_write_text
from .._json import dumps as strict_json
from .._progress import progress_bar as _progress_bar
from .._validation import finite_array, positive_number
from ..control.controllers import (
    PAPER_KP,
    PAPER_KV,
    classical_ctc,
    fuzzy_ctc,
    max_gain_ctc,
    pd_gravity,
)
from ..errors import ConfigurationError
from ..results.metrics import Metrics, compute_metrics
from ..results.result import SimulationResult
from ..sim.scenarios import Scenario, get_scenario

__all__ = [
    "CONTROLLERS",
    "Comparison",
    "ComparisonRow",
    "EqualPeakFit",
    "compare",
    "equal_peak_gains",
    "equal_peak_scale",
    "make_controller",
]

ControllerFactory = Callable[[Any, Scenario, Any], Any]

CSV_UNITS: dict[str, str] = {
    "settling_time": "s",
    "rms_error": "rad",
    "max_error": "rad",
    "rms_error_after": "rad",
    "max_error_after": "rad",
    "iae": "rad_s",
    "itae": "rad_s2",
    "peak_torque": "Nm",
    "rms_torque": "Nm",
    "torque_variation": "Nm",
    "band": "rad",
}
"""Metric -> unit suffix of its column in :meth:`Comparison.to_csv` (``settling_time_s``)."""


def _common(scenario: Scenario) -> dict[str, Any]:
    return {
        "friction_compensation": scenario.friction_compensation,
        "torque_limit": scenario.torque_limit,
    }


CONTROLLERS: dict[str, ControllerFactory] = {
    "ctc": lambda model, sc, sched: classical_ctc(model, name="CTC (Kp=300, Kv=35)", **_common(sc)),
    "fuzzy": lambda model, sc, sched: fuzzy_ctc(model, sched, name="Fuzzy CTC", **_common(sc)),
    "ctc_max": lambda model, sc, sched: max_gain_ctc(
        model, sched, name="CTC at fuzzy max gains", **_common(sc)
    ),
    "pd_g": lambda model, sc, sched: pd_gravity(
        model,
        name="PD + gravity",
        friction_compensation=sc.friction_compensation,
        torque_limit=sc.torque_limit,
    ),
}


def make_controller(key: str, model: Any, scenario: Scenario, scheduler: Any = None) -> Any:
    """Build the controller named ``key`` (see :data:`CONTROLLERS`) on ``model``.

    Raises:
        ConfigurationError: unknown key.

    """
    if key not in CONTROLLERS:
        raise ConfigurationError(f"unknown controller {key!r}; expected one of {list(CONTROLLERS)}")
    return CONTROLLERS[key](model, scenario, scheduler)


@dataclass(frozen=True)
class ComparisonRow:
    """One (scenario, controller) run: its metrics and gain summary."""

    scenario: str
    controller: str
    label: str
    metrics: Metrics
    kp_range: tuple[float, float]  # min, max over the run and joints (1/s^2 or N m/rad)
    kv_range: tuple[float, float]
    wall_time: float  # s
    steps_per_second: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "scenario": self.scenario,
            "controller": self.controller,
            "label": self.label,
            "kp_range": list(self.kp_range),
            "kv_range": list(self.kv_range),
            "wall_time": self.wall_time,
            "steps_per_second": self.steps_per_second,
            **self.metrics.as_dict(),
        }


@dataclass(frozen=True, eq=False)
class Comparison:
    """Rows for every scenario x controller, the results, and the equal-peak-torque fits.

    ``equal_peak`` maps a scenario to its :class:`EqualPeakFit` (per-joint scales s_j,
    Kp_j = 300 s_j^2, Kv_j = 35 s_j, and whether the peaks matched); in 0.1 it held one
    common scale per scenario.
    """

    rows: tuple[ComparisonRow, ...]
    results: dict[tuple[str, str], SimulationResult] = field(repr=False)
    equal_peak: dict[str, EqualPeakFit]
    scenarios: dict[str, Scenario] = field(repr=False)
    missing: tuple[tuple[str, str], ...] = ()
    """(scenario, controller) runs planned but not finished (an interrupted compare)."""

    @property
    def partial(self) -> bool:
        """True when some planned runs did not finish (Ctrl-C, lost workers)."""
        return bool(self.missing)

    def __repr__(self) -> str:
        scenarios = ", ".join(self.scenarios)
        controllers = list(dict.fromkeys(r.controller for r in self.rows))
        runs = f"{len(self.rows)} run{'s' if len(self.rows) != 1 else ''}"
        return (
            f"Comparison({runs}: scenarios [{scenarios}] x controllers {controllers}; "
            f".table(), .verdicts(), .results[(scenario, controller)])"
        )

    def row(self, scenario: str, controller: str) -> ComparisonRow:
        """Return the row of one (scenario, controller)."""
        for r in self.rows:
            if r.scenario == scenario and r.controller == controller:
                return r
        raise ConfigurationError(f"no row for scenario {scenario!r}, controller {controller!r}")

    # ---- plain-words conclusions --------------------------------------------------
    def verdicts(self) -> list[str]:
        """Plain-language findings per scenario, stating when fuzzy wins only by higher gains.

        "Wins" means: settles sooner or has a lower RMS error than classical CTC on some joint.
        "Only through higher gains" means: a fixed-gain CTC baseline with higher gains
        (``ctc_equal_peak``, the fuzzy CTC's peak torque on every joint, or ``ctc_max``)
        settles at least as soon AND has an RMS error at least as low on every joint. An
        equal-peak baseline whose peaks did not match is named as such and left out.
        """
        out = []
        for name in self.scenarios:
            keys = {r.controller for r in self.rows if r.scenario == name}
            if not {"ctc", "fuzzy"} <= keys:
                continue
            fz_row, ct_row = self.row(name, "fuzzy"), self.row(name, "ctc")
            fz, ct = fz_row.metrics, ct_row.metrics
            n = len(fz.settling_time)
            band = np.rad2deg(fz.band[0])
            k_st = int(np.sum(fz.settling_time < ct.settling_time))
            k_rms = int(np.sum(fz.rms_error < ct.rms_error))
            parts = [
                f"[{name}] settling to {band:.2g} deg: fuzzy CTC sooner than classical CTC "
                f"(Kp=300, Kv=35) on {k_st}/{n} joints "
                f"({_join(fz.settling_time, _fmt_t)} vs {_join(ct.settling_time, _fmt_t)} s); "
                f"RMS error lower on {k_rms}/{n} joints."
            ]
            wins = k_st > 0 or k_rms > 0
            if fz_row.kp_range[0] >= ct_row.kp_range[1] - 1e-9:
                parts.append(
                    f"Its gains never fall below the classical ones (Kp {fz_row.kp_range[0]:.0f}"
                    f"-{fz_row.kp_range[1]:.0f}, Kv {fz_row.kv_range[0]:.0f}"
                    f"-{fz_row.kv_range[1]:.0f}), so beating the classical CTC is built in."
                )
            dominated = {}  # baseline key -> (settles at least as soon, RMS at least as low)
            for key in ("ctc_equal_peak", "ctc_max"):
                if key not in keys:
                    continue
                b_row = self.row(name, key)
                b = b_row.metrics
                fit = self.equal_peak.get(name) if key == "ctc_equal_peak" else None
                if fit is not None and not fit.matched:
                    parts.append(
                        f"No equal-peak baseline: {fit.message}; it is left out of the verdict."
                    )
                    continue
                s_ok = int(np.sum(b.settling_time <= fz.settling_time))
                r_ok = int(np.sum(b.rms_error <= fz.rms_error))
                dominated[key] = (s_ok, r_ok)
                gains = (
                    f"Kp {_join(fit.Kp, '{:.0f}'.format)}, Kv {_join(fit.Kv, '{:.1f}'.format)}; "
                    if fit is not None
                    else ""
                )
                parts.append(
                    f"{b_row.label} ({gains}peak torque {_join(b.peak_torque, '{:.0f}'.format)} "
                    f"vs fuzzy {_join(fz.peak_torque, '{:.0f}'.format)} N m, RMS torque "
                    f"{_join(b.rms_torque, '{:.1f}'.format)} vs "
                    f"{_join(fz.rms_torque, '{:.1f}'.format)} N m) settles at least as soon on "
                    f"{s_ok}/{n} joints and has an RMS error at least as low on {r_ok}/{n}."
                )
            eq, mx = dominated.get("ctc_equal_peak"), dominated.get("ctc_max")
            if not wins:
                parts.append("Verdict: the fuzzy CTC does not beat the classical CTC here.")
            elif eq == (n, n):
                parts.append(
                    "Verdict: the fuzzy CTC wins ONLY THROUGH HIGHER GAINS: at equal peak "
                    "torque a fixed-gain CTC does at least as well on every joint."
                )
            elif mx == (n, n):
                mixed = (
                    f" At equal peak torque the picture is mixed: fixed gains settle at least as "
                    f"soon on {eq[0]}/{n} joints, the fuzzy CTC has the lower RMS error on "
                    f"{n - eq[1]}/{n}."
                    if eq is not None
                    else ""
                )
                parts.append(
                    "Verdict: the fuzzy CTC wins ONLY THROUGH HIGHER GAINS: fixed gains at its "
                    "maximum do at least as well on every joint (with more peak torque)." + mixed
                )
            else:
                parts.append(
                    "Verdict: the fuzzy CTC keeps an advantage over the fixed-gain "
                    "baselines with higher gains."
                )
            fz_tv, ct_tv = fz.torque_variation.sum(), ct.torque_variation.sum()
            parts.append(
                f"Torque total variation (smoothness): fuzzy {fz_tv:.4g} vs classical "
                f"{ct_tv:.4g} N m ({'smoother' if fz_tv < ct_tv else 'NOT smoother'})."
            )
            out.append(" ".join(parts))
        return out

    # ---- tables --------------------------------------------------------------------
    def table(self) -> str:
        """Return a readable fixed-width table of the rows.

        Columns: settling time (s, per joint), RMS error (deg), after-transient RMS error
        (deg), peak torque (N m), Kp range.
        """
        w = max([30, *(len(r.label) for r in self.rows)])
        head = (
            f"{'scenario':<12} {'controller':<{w}} {'settling time (s) j1/j2/j3':<28} "
            f"{'RMS e (deg)':<22} {'RMS e after transient':<24} {'peak |tau| (N m)':<22} "
            f"{'Kp range':<14}"
        )
        lines = [head, "-" * len(head)]
        for r in self.rows:
            m = r.metrics
            lines.append(
                f"{r.scenario:<12} {r.label:<{w}} {_join(m.settling_time, _fmt_t):<28} "
                f"{_join(np.rad2deg(m.rms_error), '{:.3g}'.format):<22} "
                f"{_join(np.rad2deg(m.rms_error_after), '{:.2g}'.format):<24} "
                f"{_join(m.peak_torque, '{:.0f}'.format):<22} "
                f"{r.kp_range[0]:.0f}-{r.kp_range[1]:.0f}"
            )
        return "\n".join(lines)

    def to_json(self, path: str | os.PathLike[str]) -> Path:
        """Write rows, equal-peak fits, scenarios and verdicts as strict JSON (atomically).

        ``partial`` is true, and ``missing`` lists the (scenario, controller) runs that did
        not finish, for an interrupted comparison. NaN and inf are written as ``null``
        (a settling time of ``null`` means the run never settled: ``inf`` in Python).

        ``equal_peak_scale`` maps a scenario to its per-joint scales (a list; one number
        in 0.1), ``equal_peak`` to the whole :meth:`EqualPeakFit.as_dict`.
        """
        doc = {
            "partial": self.partial,
            "missing": [{"scenario": sc, "controller": key} for sc, key in self.missing],
            "rows": [r.as_dict() for r in self.rows],
            "equal_peak_scale": {k: f.scale.tolist() for k, f in self.equal_peak.items()},
            "equal_peak": {k: f.as_dict() for k, f in self.equal_peak.items()},
            "scenarios": {k: s.summary() for k, s in self.scenarios.items()},
            "verdicts": self.verdicts(),
            "units": {
                "settling_time": "s",
                "errors": "rad",
                "iae": "rad s",
                "itae": "rad s^2",
                "torques": "N m",
                "Kp": "1/s^2 (PD+G: N m/rad)",
                "Kv": "1/s (PD+G: N m s/rad)",
            },
        }
        return atomic_write_text(
            path, strict_json(doc, indent=2, default=_json_safe), what="JSON file"
        )

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """One row per (scenario, controller, joint) with every metric (written atomically).

        Column names end in their unit (:data:`CSV_UNITS`): ``settling_time_s``,
        ``rms_error_rad``, ``iae_rad_s``, ``peak_torque_Nm``, ... The gain columns
        ``kp_min_per_s2`` etc. hold 1/s^2 and 1/s for the CTC rows; the PD + gravity rows
        (``pd_g``) hold N m/rad and N m s/rad there.
        """
        metric_names = list(CSV_UNITS)

        def write(fh: Any) -> None:
            w = csv.writer(fh)
            w.writerow(
                [
                    "scenario",
                    "controller",
                    "label",
                    "joint",
                    *[f"{k}_{u}" for k, u in CSV_UNITS.items()],
                    "kp_min_per_s2",
                    "kp_max_per_s2",
                    "kv_min_per_s",
                    "kv_max_per_s",
                ]
            )
            for r in self.rows:
                for j in range(len(r.metrics.rms_error)):
                    w.writerow(
                        [
                            r.scenario,
                            r.controller,
                            r.label,
                            j + 1,
                            *[repr(float(getattr(r.metrics, k)[j])) for k in metric_names],
                            *r.kp_range,
                            *r.kv_range,
                        ]
                    )

        return atomic_write(path, write, text=True, newline="", what="CSV file")


def _fmt_t(x: float) -> str:
    return "never" if not math.isfinite(x) else f"{x:.3f}"


def _join(values: Any, fmt: Callable[[float], str]) -> str:
    return "/".join(fmt(float(v)) for v in values)


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return repr(obj)


def _row(scenario: Scenario, key: str, res: SimulationResult) -> ComparisonRow:
    m = compute_metrics(res, band=scenario.band, transient=scenario.transient)
    wall = float(res.meta.get("wall_time", float("nan")))
    steps = res.n_samples - 1
    return ComparisonRow(
        scenario=scenario.name,
        controller=key,
        label=str(res.meta.get("controller", key)),
        metrics=m,
        kp_range=(float(res.Kp.min()), float(res.Kp.max())),
        kv_range=(float(res.Kv.min()), float(res.Kv.max())),
        wall_time=wall,
        steps_per_second=steps / wall if wall > 0 else float("nan"),
    )


@dataclass(frozen=True, eq=False)
class EqualPeakFit:
    """Per-joint gain scales of the fixed-gain CTC whose peak torque matches a target.

    Joint j runs Kp_j = 300 s_j^2 (1/s^2), Kv_j = 35 s_j (1/s): its closed-loop poles scale
    by s_j and the damping ratio stays the classical one.

    Attributes:
        scale: s_j per joint.
        Kp: 300 s_j^2 per joint (1/s^2).
        Kv: 35 s_j per joint (1/s).
        target: the peak |tau_j| to match, per joint (N m).
        peak: the peak |tau_j| of the run at ``scale`` (N m).
        matched: every joint within ``rtol``: |peak_j / target_j - 1| <= rtol.
        rtol: the relative tolerance.
        runs: simulations used.
        message: why it is not matched ("" when matched).

    """

    scale: np.ndarray
    Kp: np.ndarray
    Kv: np.ndarray
    target: np.ndarray
    peak: np.ndarray
    matched: bool
    rtol: float
    runs: int
    message: str = ""

    @property
    def mismatch(self) -> np.ndarray:
        """peak_j / target_j - 1 per joint."""
        return self.peak / self.target - 1.0

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict (gains in 1/s^2 and 1/s, torques in N m)."""
        return {
            "scale": self.scale.tolist(),
            "Kp": self.Kp.tolist(),
            "Kv": self.Kv.tolist(),
            "target_peak": self.target.tolist(),
            "peak": self.peak.tolist(),
            "mismatch": self.mismatch.tolist(),
            "matched": self.matched,
            "rtol": self.rtol,
            "runs": self.runs,
            "message": self.message,
        }


def equal_peak_gains(
    scenario: Scenario,
    model: Any,
    plant: Any,
    target_peak: Any,
    *,
    lo: float = 0.25,
    hi: float = 8.0,
    iterations: int = 40,
    rtol: float = 1e-3,
) -> tuple[EqualPeakFit, SimulationResult]:
    """Per-joint gain scales s_j (Kp_j = 300 s_j^2, Kv_j = 35 s_j) matching ``target_peak``.

    The peak of joint j depends on every joint's gain, not only on s_j: the mass matrix
    couples the joints (at the matched point of ``mass``, d log peak_3 / d log s_2 is about
    0.7, comparable to the diagonal terms), so one joint at a time oscillates. The search
    is Newton's method on g_j(log s) = log(peak_j / target_j), j = 1..n, with the
    Jacobian by forward differences (n + 1 runs an iteration) and steps of at most a factor
    1.5 in each s_j; a joint whose peak does not follow its own gain
    (|d log peak_j / d log s_j| < 1e-3) is not moved. It stops when every
    |peak_j / target_j - 1| <= ``rtol``. Where the target is the scenario's torque limit,
    every scale from the one that first reaches the limit up matches: the search returns the
    first it meets, so that joint's scale is not unique.

    The result is never silently off: :attr:`EqualPeakFit.matched` is False, with the
    reason in :attr:`EqualPeakFit.message`, when a joint needs a scale outside [lo, hi] or
    the runs run out.

    Args:
        scenario: the scenario the runs use.
        model: the controller's robot.
        plant: the plant.
        target_peak: peak |tau_j| to match, per joint (N m), > 0.
        lo: smallest scale allowed.
        hi: largest scale allowed.
        iterations: most runs after the first one at s = 1 (clipped to [lo, hi]);
            a Newton iteration costs n + 1.
        rtol: relative tolerance on every joint's peak.

    Returns:
        The fit and the run at its scales.

    Raises:
        ConfigurationError: ``lo``/``hi`` not finite with 0 < lo < hi, ``iterations`` not
            an integer in [0, 60] (each costs one simulation), ``rtol`` not in (0, 0.1], or
            ``target_peak`` not a 1-D array of positive finite torques, one per joint.

    """
    lo, hi = positive_number("lo", lo, "finite and"), positive_number("hi", hi, "finite and")
    if not lo < hi:
        raise ConfigurationError(f"need lo < hi for the gain-scale search; got lo={lo}, hi={hi}")
    iterations = _count("iterations", iterations, 0, _MAX_BISECTIONS)
    rtol = positive_number("rtol", rtol, "finite and")
    if rtol > 0.1:
        raise ConfigurationError(f"rtol must be in (0, 0.1] (relative peak error); got {rtol}")
    target = finite_array("target_peak", target_peak)
    if target.ndim != 1 or not (target > 0).all():
        raise ConfigurationError(
            f"target_peak must be a 1-D array of peak torques > 0 (N m), one per joint; "
            f"got {target.tolist()}"
        )
    n = target.size
    x_lo, x_hi = math.log(lo), math.log(hi)

    def run(x: np.ndarray) -> tuple[np.ndarray, SimulationResult]:
        s = np.exp(x)
        ctrl = classical_ctc(
            model,
            Kp=PAPER_KP * s * s,
            Kv=PAPER_KV * s,
            name=_equal_peak_label(s, True),
            **_common(scenario),
        )
        res = scenario.run(ctrl, plant)
        return np.abs(res.tau).max(axis=0), res

    def done(peak: np.ndarray) -> np.ndarray:
        return np.abs(peak / target - 1.0) <= rtol

    x = np.full(n, min(max(0.0, x_lo), x_hi))
    peak, res = run(x)
    runs = 1
    while not done(peak).all() and runs + n + 1 <= iterations + 1:
        g = np.log(peak / target)
        # Jacobian d log peak_j / d log s_k by forward differences (the joints are coupled)
        J = np.empty((n, n))
        for k in range(n):
            xk = x.copy()
            xk[k] += _FD_STEP if x[k] + _FD_STEP <= x_hi else -_FD_STEP
            pk, _ = run(xk)
            J[:, k] = (np.log(pk / target) - g) / (xk[k] - x[k])
        runs += n
        # a joint whose peak does not follow its own gain stays where it is
        dx = np.zeros(n)
        free = np.abs(np.diag(J)) >= _FLAT_SLOPE
        if free.any():
            dx[free] = np.linalg.lstsq(J[np.ix_(free, free)], -g[free], rcond=None)[0]
        dx = np.clip(dx, -_MAX_LOG_STEP, _MAX_LOG_STEP)
        x_new = np.clip(x + dx, x_lo, x_hi)
        if np.array_equal(x_new, x):
            break  # no move left inside [lo, hi]
        x = x_new
        peak, res = run(x)
        runs += 1
    ok = done(peak)
    message = ""
    if not ok.all():
        bad = np.flatnonzero(~ok)
        details = ", ".join(
            f"joint {j + 1}: peak {peak[j]:.4g} N m vs target {target[j]:.4g} N m at "
            f"s = {math.exp(x[j]):.4g}" + (" (a bound)" if x[j] in (x_lo, x_hi) else "")
            for j in bad
        )
        message = (
            f"peak torque not matched to {rtol:g} (relative) within s in [{lo:g}, {hi:g}] "
            f"after {runs} runs: {details}; the peak of these joints is set by something "
            f"other than the gains (feed-forward, disturbance, torque limit) or needs a "
            f"wider [lo, hi]"
        )
        res.meta["controller"] = _equal_peak_label(np.exp(x), False)
    s = np.exp(x)
    fit = EqualPeakFit(
        scale=s,
        Kp=PAPER_KP * s * s,
        Kv=PAPER_KV * s,
        target=target,
        peak=peak,
        matched=bool(ok.all()),
        rtol=rtol,
        runs=runs,
        message=message,
    )
    return fit, res


def equal_peak_scale(
    scenario: Scenario,
    model: Any,
    plant: Any,
    target_peak: Any,
    **options: Any,
) -> tuple[np.ndarray, SimulationResult]:
    """Per-joint scales s_j of :func:`equal_peak_gains` and the run; raise if not matched.

    In 0.1 this returned one common scale (max_j peak_j / target_j = 1, binding on one
    joint only) and a bound silently when the target was out of reach.

    Raises:
        ConfigurationError: as :func:`equal_peak_gains`, or the peaks are not matched
            (the message names the joints, their peaks and the fix).

    """
    fit, res = equal_peak_gains(scenario, model, plant, target_peak, **options)
    if not fit.matched:
        raise ConfigurationError(fit.message)
    return fit.scale, res


def _equal_peak_label(s: np.ndarray, matched: bool) -> str:
    scales = _join(s, "{:.3g}".format)
    return f"CTC equal peak torque (x{scales})" if matched else f"CTC peaks NOT matched (x{scales})"


def compare(
    scenarios: Sequence[str | Scenario] = ("paper",),
    controllers: Sequence[str] = ("ctc", "fuzzy", "ctc_max", "pd_g"),
    *,
    model: Any = None,
    scheduler: Any = None,
    equal_peak: bool = True,
    quiet: bool = True,
    progress: Callable[[str], None] | None = None,
    progress_bar: bool | None = None,
    executor: Any = None,
    chunk_size: int | None = None,
) -> Comparison:
    """Run every controller on every scenario; add the equal-peak-torque CTC baseline.

    Args:
        scenarios: names or :class:`Scenario` objects.
        controllers: keys of :data:`CONTROLLERS`.
        model: the controller's nominal robot (default ``load_puma()``).
        scheduler: fuzzy gain scheduler (default ``paper_scheduler``).
        equal_peak: add ``ctc_equal_peak`` (needs ``fuzzy`` among ``controllers``): fixed
            gains whose peak torque matches the fuzzy CTC's on every joint
            (:func:`equal_peak_gains`).
        quiet: no per-run progress bars.
        progress: called with a short message before each run (the CLI prints it).
        progress_bar: a tqdm bar over the runs (a widget in Jupyter); None (default):
            shown in Jupyter or on a terminal, unless ``progress`` is given.
        executor: None (every run here, in order) or an object with ``submit(fn, *args)``
            (``concurrent.futures``, a dask ``Client``): the controller runs of all
            scenarios are submitted at once, then the equal-peak searches, one task per
            scenario (their runs depend on each other). The numbers do not depend on it.
        chunk_size: controller runs per executor task (default 1: one task per run).

    Raises:
        ConfigurationError: empty, duplicated or unknown scenario or controller names.
        KeyboardInterrupt: Ctrl-C; its ``partial`` attribute holds a :class:`Comparison`
            of the runs finished so far (``.missing`` lists the others) and ``planned`` the
            number of runs planned.
        WorkersLost: workers of ``executor`` died and runs were lost; ``partial`` and
            ``planned`` as for Ctrl-C.

    """
    from .executors import TasksInterrupted, WorkersLost, chunk_bounds, run_tasks

    names = _names(
        "scenarios", scenarios, (str, Scenario), ["paper"], "the names `puma-fuzzy scenarios` lists"
    )
    scs = [get_scenario(s) for s in names]
    controllers = _names("controllers", controllers, str, ["ctc", "fuzzy"], str(list(CONTROLLERS)))
    for key in controllers:
        if key not in CONTROLLERS:
            raise ConfigurationError(
                f"unknown controller {key!r}; expected one of {list(CONTROLLERS)}"
            )
    _no_duplicates("scenarios", [sc.name for sc in scs])
    _no_duplicates("controllers", list(controllers))
    if model is None:
        from ..model.puma import load_puma

        model = load_puma()
    if scheduler is None and any(k in ("fuzzy", "ctc_max") for k in controllers):
        from ..control.controllers import _default_scheduler

        scheduler = _default_scheduler(model.nv)
    results: dict[tuple[str, str], SimulationResult] = {}
    fits: dict[str, EqualPeakFit] = {}
    with_eq = equal_peak and "fuzzy" in controllers
    per_scenario = len(controllers) + int(with_eq)
    bar = _progress_bar(
        progress_bar if progress is None or progress_bar is not None else False,
        total=len(scs) * per_scenario,
        desc="compare",
        unit="run",
    )
    plants = {sc.name: sc.plant(model) for sc in scs}

    def step(message: str) -> None:
        if progress:
            progress(message)
        if bar is not None:
            bar.set_postfix_str(message)

    def tick(n: int = 1) -> None:
        if bar is not None:
            bar.update(n)

    def fit_task(sc: Scenario) -> tuple[Any, ...]:
        target = np.abs(results[(sc.name, "fuzzy")].tau).max(axis=0)
        return (sc, model, plants[sc.name], target)

    def keep_fit(sc: Scenario, fit: EqualPeakFit, res: SimulationResult) -> None:
        fits[sc.name] = fit
        results[(sc.name, "ctc_equal_peak")] = res

    try:
        if executor is None:
            for sc in scs:
                for key in controllers:
                    step(f"{sc.name}: {key}")
                    results[(sc.name, key)] = _run_controller(
                        key, model, sc, scheduler, plants[sc.name], quiet
                    )
                    tick()
                if with_eq:
                    step(f"{sc.name}: ctc_equal_peak (search for the per-joint gain scales)")
                    keep_fit(sc, *_fit_equal_peak(*fit_task(sc)))
                    tick()
        else:
            pairs = [(sc, key) for sc in scs for key in controllers]
            step(f"{len(pairs)} controller runs on the executor")
            runs = [(key, model, sc, scheduler, plants[sc.name], True) for sc, key in pairs]
            bounds = chunk_bounds(len(runs), 1 if chunk_size is None else chunk_size)
            tasks = [(runs[lo:hi],) for lo, hi in bounds]
            try:
                done = run_tasks(_run_controllers, tasks, executor=executor, progress=False)
            except (TasksInterrupted, WorkersLost) as exc:
                for c, chunk in exc.done.items():
                    for i, res in enumerate(chunk, start=bounds[c][0]):
                        results[(pairs[i][0].name, pairs[i][1])] = res
                raise
            out = [res for chunk in done for res in chunk]
            for (sc, key), res in zip(pairs, out, strict=True):
                results[(sc.name, key)] = res
            tick(len(pairs))
            if with_eq:
                step(f"{len(scs)} equal-peak searches on the executor")
                fit_tasks = [fit_task(sc) for sc in scs]
                try:
                    found = run_tasks(_fit_equal_peak, fit_tasks, executor=executor, progress=False)
                except (TasksInterrupted, WorkersLost) as exc:
                    for i, (fit, res) in exc.done.items():
                        keep_fit(scs[i], fit, res)
                    raise
                for sc, (fit, res) in zip(scs, found, strict=True):
                    keep_fit(sc, fit, res)
                tick(len(scs))
    except (KeyboardInterrupt, WorkersLost) as exc:
        # keep what is done: the caller (e.g. the CLI) writes it as a marked partial file
        exc.partial = _assemble(scs, controllers, results, fits, with_eq)  # type: ignore[union-attr]
        exc.planned = len(scs) * per_scenario  # type: ignore[union-attr]
        raise
    finally:
        if bar is not None:
            bar.close()
    return _assemble(scs, controllers, results, fits, with_eq)


def _run_controllers(runs: list[tuple[Any, ...]]) -> list[SimulationResult]:
    """Executor task: several controller runs (module level, so it pickles)."""
    return [_run_controller(*args) for args in runs]


def _run_controller(
    key: str, model: Any, scenario: Scenario, scheduler: Any, plant: Any, quiet: bool
) -> SimulationResult:
    """One controller's run on one scenario (a module-level task: picklable)."""
    return scenario.run(make_controller(key, model, scenario, scheduler), plant, quiet=quiet)


def _fit_equal_peak(
    scenario: Scenario, model: Any, plant: Any, target: np.ndarray
) -> tuple[EqualPeakFit, SimulationResult]:
    """Run the equal-peak search of one scenario (a module-level task: picklable)."""
    return equal_peak_gains(scenario, model, plant, target)


def _assemble(
    scs: list[Scenario],
    controllers: Sequence[str],
    results: dict[tuple[str, str], SimulationResult],
    fits: dict[str, EqualPeakFit],
    with_eq: bool = False,
) -> Comparison:
    """Build the comparison of the finished runs, rows in scenario then controller order.

    Planned runs that did not finish are listed in ``missing``.
    """
    planned = [*controllers, *(["ctc_equal_peak"] if with_eq else [])]
    missing = tuple((sc.name, k) for sc in scs for k in planned if (sc.name, k) not in results)
    rows = [
        _row(sc, key, results[(sc.name, key)])
        for sc in scs
        for key in (*controllers, "ctc_equal_peak")
        if (sc.name, key) in results
    ]
    done = {r.scenario for r in rows}
    ordered = {k: results[k] for k in ((r.scenario, r.controller) for r in rows)}
    scenarios = {s.name: s for s in scs if s.name in done}
    return Comparison(tuple(rows), ordered, fits, scenarios, missing=missing)


_MAX_BISECTIONS = 60  # runs of one equal-peak search at most
_FD_STEP = 0.01  # log s step of the forward differences
_FLAT_SLOPE = 1e-3  # |d log peak_j / d log s_j| below this: the peak does not follow the gain
_MAX_LOG_STEP = math.log(1.5)  # largest change of log s_j in one Newton step


def _names(what: str, values: Any, kind: Any, example: list[str], choices: str) -> tuple:
    """Return ``values`` as a non-empty tuple of names (a bare string is refused)."""
    if isinstance(values, (str, bytes, Scenario)) or not isinstance(values, Iterable):
        raise ConfigurationError(f"{what} must be a list of names, e.g. {example}; got {values!r}")
    out = tuple(values)
    if not out:
        raise ConfigurationError(f"{what} is empty; give at least one of {choices}")
    for v in out:
        if not isinstance(v, kind):
            raise ConfigurationError(f"{what} must hold names (str); got {v!r} in {values!r}")
    return out


def _no_duplicates(what: str, names: list[str]) -> None:
    seen = {n for n in names if names.count(n) > 1}
    if seen:
        raise ConfigurationError(
            f"{what} lists {sorted(seen)} more than once; each run is keyed by its name, "
            f"give each once"
        )


def _count(name: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigurationError(f"{name} must be an integer in [{lo}, {hi}]; got {value!r}")
    if not lo <= int(value) <= hi:
        raise ConfigurationError(f"{name} must be in [{lo}, {hi}]; got {value!r}")
    return int(value)
