"""An honest comparison: every controller on every scenario, plus equal-peak-torque baselines.

Controllers (keys of :data:`CONTROLLERS`):

- ``ctc``: classical CTC, the paper's Kp = 300, Kv = 35.
- ``fuzzy``: fuzzy CTC (``paper_scheduler``); its gains never fall below the classical ones.
- ``ctc_max``: fixed-gain CTC at the fuzzy scheduler's MAXIMUM gains.
- ``pd_g``: PD + gravity compensation, gains = CTC gains times diag M(0).
- ``ctc_equal_peak`` (added by :func:`compare` when ``equal_peak=True``): fixed-gain CTC with
  the classical damping ratio, Kp = 300 s^2, Kv = 35 s, its scale s found by bisection so
  that its peak torque on every joint is at most the fuzzy CTC's, with equality on one joint.

If the fuzzy CTC settles sooner than ``ctc`` but not sooner than ``ctc_max`` or
``ctc_equal_peak``, its advantage comes from higher gains, and :meth:`Comparison.verdicts`
says so in plain words.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._files import atomic_write, atomic_write_text
from .._progress import progress_bar as _progress_bar
from .._validation import finite_array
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
    "compare",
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
    """Rows for every scenario x controller, the results, and the equal-peak-torque scales."""

    rows: tuple[ComparisonRow, ...]
    results: dict[tuple[str, str], SimulationResult] = field(repr=False)
    equal_peak: dict[str, float]  # scenario -> gain scale s (Kp = 300 s^2, Kv = 35 s)
    scenarios: dict[str, Scenario] = field(repr=False)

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
        (``ctc_equal_peak``, peak torque <= fuzzy's on every joint, or ``ctc_max``) settles at
        least as soon AND has an RMS error at least as low on every joint.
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
                    f"-{fz_row.kv_range[1]:.0f})."
                )
            dominated = {}  # baseline key -> (settles at least as soon, RMS at least as low)
            for key in ("ctc_equal_peak", "ctc_max"):
                if key not in keys:
                    continue
                b_row = self.row(name, key)
                b = b_row.metrics
                s_ok = int(np.sum(b.settling_time <= fz.settling_time))
                r_ok = int(np.sum(b.rms_error <= fz.rms_error))
                dominated[key] = (s_ok, r_ok)
                parts.append(
                    f"{b_row.label} (peak torque {_join(b.peak_torque, '{:.0f}'.format)} vs fuzzy "
                    f"{_join(fz.peak_torque, '{:.0f}'.format)} N m) settles at least as soon on "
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
        head = (
            f"{'scenario':<12} {'controller':<30} {'settling time (s) j1/j2/j3':<28} "
            f"{'RMS e (deg)':<22} {'RMS e after transient':<24} {'peak |tau| (N m)':<22} "
            f"{'Kp range':<14}"
        )
        lines = [head, "-" * len(head)]
        for r in self.rows:
            m = r.metrics
            lines.append(
                f"{r.scenario:<12} {r.label:<30} {_join(m.settling_time, _fmt_t):<28} "
                f"{_join(np.rad2deg(m.rms_error), '{:.3g}'.format):<22} "
                f"{_join(np.rad2deg(m.rms_error_after), '{:.2g}'.format):<24} "
                f"{_join(m.peak_torque, '{:.0f}'.format):<22} "
                f"{r.kp_range[0]:.0f}-{r.kp_range[1]:.0f}"
            )
        return "\n".join(lines)

    def to_json(self, path: str | os.PathLike[str]) -> Path:
        """Write rows, equal-peak scales, scenarios and verdicts as JSON (atomically)."""
        doc = {
            "rows": [r.as_dict() for r in self.rows],
            "equal_peak_scale": self.equal_peak,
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
            path, json.dumps(doc, indent=2, default=_json_safe), what="JSON file"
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


def equal_peak_scale(
    scenario: Scenario,
    model: Any,
    plant: Any,
    target_peak: np.ndarray,
    *,
    lo: float = 0.25,
    hi: float = 8.0,
    iterations: int = 14,
) -> tuple[float, SimulationResult]:
    """Gain scale s with Kp = 300 s^2, Kv = 35 s whose peak torque matches ``target_peak``.

    Bisection on log s for max_j peak_j(s) / target_j = 1 (the closed-loop poles scale by s,
    the damping ratio stays the classical one). Returns s and the run at s; if even ``hi``
    stays below the target, returns ``hi`` (and ``lo`` if ``lo`` already exceeds it).

    Raises:
        ConfigurationError: ``lo``/``hi`` not finite with 0 < lo < hi, ``iterations`` not
            an integer in [0, 60] (each costs one simulation; 60 halvings reach float
            precision), or ``target_peak`` not positive and finite.

    """
    lo, hi = _positive_number("lo", lo), _positive_number("hi", hi)
    if not lo < hi:
        raise ConfigurationError(f"need lo < hi for the gain-scale bisection; got lo={lo}, hi={hi}")
    iterations = _count("iterations", iterations, 0, _MAX_BISECTIONS)
    target = finite_array("target_peak", target_peak)
    if target.ndim != 1 or not (target > 0).all():
        raise ConfigurationError(
            f"target_peak must be a 1-D array of peak torques > 0 (N m), one per joint; "
            f"got {target.tolist()}"
        )

    def run(s: float) -> tuple[float, SimulationResult]:
        ctrl = classical_ctc(
            model,
            Kp=PAPER_KP * s * s,
            Kv=PAPER_KV * s,
            name=f"CTC equal peak torque (x{s:.3g})",
            **_common(scenario),
        )
        res = scenario.run(ctrl, plant)
        return float((np.abs(res.tau).max(axis=0) / target).max()), res

    r_lo, res_lo = run(lo)
    if r_lo >= 1.0:
        return lo, res_lo
    r_hi, res_hi = run(hi)
    if r_hi <= 1.0:
        return hi, res_hi
    a, b = math.log(lo), math.log(hi)
    best = (lo, res_lo)
    for _ in range(iterations):
        mid = 0.5 * (a + b)
        r, res = run(math.exp(mid))
        if r <= 1.0:
            a, best = mid, (math.exp(mid), res)
        else:
            b = mid
    return best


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
) -> Comparison:
    """Run every controller on every scenario; add the equal-peak-torque CTC baseline.

    Args:
        scenarios: names or :class:`Scenario` objects.
        controllers: keys of :data:`CONTROLLERS`.
        model: the controller's nominal robot (default ``load_puma()``).
        scheduler: fuzzy gain scheduler (default ``paper_scheduler``).
        equal_peak: add ``ctc_equal_peak`` (needs ``fuzzy`` among ``controllers``).
        quiet: no per-run progress bars.
        progress: called with a short message before each run (the CLI prints it).
        progress_bar: a tqdm bar over the runs (a widget in Jupyter); None (default):
            shown in Jupyter or on a terminal, unless ``progress`` is given.

    Raises:
        ConfigurationError: empty, duplicated or unknown scenario or controller names.
        KeyboardInterrupt: Ctrl-C; its ``partial`` attribute holds a :class:`Comparison`
            of the runs finished so far and ``planned`` the number of runs planned.

    """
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
    rows: list[ComparisonRow] = []
    results: dict[tuple[str, str], SimulationResult] = {}
    scales: dict[str, float] = {}
    bar = _progress_bar(
        progress_bar if progress is None or progress_bar is not None else False,
        total=len(scs) * (len(controllers) + int(equal_peak and "fuzzy" in controllers)),
        desc="compare",
        unit="run",
    )

    def step(message: str) -> None:
        if progress:
            progress(message)
        if bar is not None:
            bar.set_postfix_str(message)

    try:
        for sc in scs:
            plant = sc.plant(model)
            for key in controllers:
                step(f"{sc.name}: {key}")
                ctrl = make_controller(key, model, sc, scheduler)
                res = sc.run(ctrl, plant, quiet=quiet)
                results[(sc.name, key)] = res
                rows.append(_row(sc, key, res))
                if bar is not None:
                    bar.update(1)
            if equal_peak and (sc.name, "fuzzy") in results:
                step(f"{sc.name}: ctc_equal_peak (bisection on the gain scale)")
                target = np.abs(results[(sc.name, "fuzzy")].tau).max(axis=0)
                s, res = equal_peak_scale(sc, model, plant, target)
                scales[sc.name] = s
                results[(sc.name, "ctc_equal_peak")] = res
                rows.append(_row(sc, "ctc_equal_peak", res))
                if bar is not None:
                    bar.update(1)
    except KeyboardInterrupt as exc:
        # keep what is done: the caller (e.g. the CLI) can still write the finished runs
        done = {r.scenario for r in rows}
        exc.partial = Comparison(  # type: ignore[attr-defined]
            tuple(rows), results, scales, {s.name: s for s in scs if s.name in done}
        )
        per_scenario = len(controllers) + int(equal_peak and "fuzzy" in controllers)
        exc.planned = len(scs) * per_scenario  # type: ignore[attr-defined]
        raise
    finally:
        if bar is not None:
            bar.close()
    return Comparison(tuple(rows), results, scales, {s.name: s for s in scs})


_MAX_BISECTIONS = 60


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


def _positive_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigurationError(f"{name} must be a real number > 0; got {value!r}")
    x = float(value)
    if not (math.isfinite(x) and x > 0):
        raise ConfigurationError(f"{name} must be finite and > 0; got {value!r}")
    return x


def _count(name: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigurationError(f"{name} must be an integer in [{lo}, {hi}]; got {value!r}")
    if not lo <= int(value) <= hi:
        raise ConfigurationError(f"{name} must be in [{lo}, {hi}]; got {value!r}")
    return int(value)
