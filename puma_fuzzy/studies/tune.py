r"""Tune a controller family on a set of conditions with optuna, candidates as batch rows.

:func:`tune` asks the optimiser for ``batch_size`` candidates at a time, runs candidates x
conditions as the rows of one :func:`~puma_fuzzy.simulate_batch` (or of several, on an
executor), and tells it each candidate's :class:`~puma_fuzzy.studies.cost.Cost`. Samplers
(optuna, the optional extra ``[tune]``): ``"tpe"`` (multivariate TPE with a constant liar for
the batch), ``"cmaes"`` (CMA-ES, one generation per batch), ``"random"``. The same seed and
budget give the same :class:`TuningResult`. The winner (the best feasible candidate) is then
run on held-out conditions, and :meth:`Evaluation.paired` compares two controllers there
condition by condition (a bootstrap confidence interval of the mean difference).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .._json import dumps as strict_json
from .._validation import whole_number
from ..errors import ConfigurationError, MissingDependencyError
from .conditions import Conditions
from .cost import Cost, term_values
from .executors import WorkersLost
from .families import Family

__all__ = [
    "MAX_TRIALS",
    "SAMPLERS",
    "Evaluation",
    "TuningInterrupted",
    "TuningResult",
    "evaluate",
    "evaluate_candidates",
    "tune",
]

SAMPLERS = ("tpe", "cmaes", "random")


# ---- evaluation of candidates ----------------------------------------------------------------
def _run(family: Family, nominal: Any, params: dict[str, np.ndarray], cond: Conditions,
         options: dict[str, Any]) -> dict[str, Any]:  # fmt: skip
    """Simulate K candidates x C conditions; metrics (K C, n) and divergence flags (K C,)."""
    from ..sim.batch import simulate_batch

    K = next(iter(params.values())).shape[0]
    C = cond.n_conditions
    rows = {k: np.repeat(v, C, axis=0) for k, v in params.items()}
    ctrl = family.build(nominal, rows, **options)
    args = cond.rows(K)
    plants = args.pop("plants")
    res = simulate_batch(
        plants,
        ctrl,
        cond.trajectory,
        cond.t_final,
        cond.dt,
        log_every=0,
        on_divergence="flag",
        progress=False,
        **args,
    )
    return {"metrics": res.metrics, "diverged": res.diverged}


def evaluate_candidates(
    family: Family,
    nominal: Any,
    params: dict[str, np.ndarray],
    conditions: Conditions,
    cost: Cost,
    controller_options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Evaluate K candidates (parameters (K, n) each) on C conditions.

    Returns ``per_joint`` term -> (K, C, n), ``diverged`` (K, C) and the cost's ``value``,
    ``terms``, ``violation``, ``feasible`` (each (K,)). Runs the ideal-measurement twin of
    every run when the cost uses ``noise_torque``.
    """
    options = dict(controller_options or {})
    n = int(nominal.nv)
    K = next(iter(params.values())).shape[0]
    C = conditions.n_conditions
    full = family.complete(params, K, n)
    run = _run(family, nominal, full, conditions, dict(options))
    ideal = None
    if cost.needs_ideal_run and conditions.measured:
        ideal = _run(family, nominal, full, conditions.ideal_measurement(), dict(options))[
            "metrics"
        ]
    terms = term_values(run["metrics"], conditions.t_final, ideal)
    per_joint = {k: v.reshape(K, C, n) for k, v in terms.items()}
    diverged = np.asarray(run["diverged"]).reshape(K, C)
    out = cost.evaluate(per_joint, diverged)
    out["per_joint"] = per_joint
    out["diverged"] = diverged
    return out


def _evaluate_task(family, nominal, params, conditions, cost, options):  # noqa: ANN001
    """Executor task: evaluate one chunk of candidates (module level, so it pickles)."""
    return evaluate_candidates(family, nominal, params, conditions, cost, options)


def _evaluate(family, nominal, params, conditions, cost, options, executor, chunk_size):  # noqa: ANN001
    """Evaluate K candidates, in chunks of candidates on ``executor`` when one is given."""
    K = next(iter(params.values())).shape[0]
    if executor is None and chunk_size is None:
        return evaluate_candidates(family, nominal, params, conditions, cost, options)
    from .executors import chunk_bounds, run_tasks

    bounds = chunk_bounds(K, chunk_size)
    tasks = [
        (family, nominal, {k: v[lo:hi] for k, v in params.items()}, conditions, cost, options)
        for lo, hi in bounds
    ]
    parts = run_tasks(_evaluate_task, tasks, executor=executor, progress=False, desc="candidates")
    out: dict[str, Any] = {}
    for key in ("value", "violation", "feasible"):
        out[key] = np.concatenate([p[key] for p in parts])
    out["diverged"] = np.concatenate([p["diverged"] for p in parts])
    out["terms"] = {k: np.concatenate([p["terms"][k] for p in parts]) for k in parts[0]["terms"]}
    out["per_joint"] = {
        k: np.concatenate([p["per_joint"][k] for p in parts]) for k in parts[0]["per_joint"]
    }
    return out


# ---- results ---------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Evaluation:
    """One controller on C conditions: per-condition terms and cost.

    Attributes:
        label: the conditions' label.
        cost: (C,) the cost of each condition alone.
        terms: term -> (C,) joint-weighted values per condition.
        per_joint: term -> (C, n).
        diverged: (C,).
        feasible: whether the constraints hold on every condition.
        violation: the largest relative constraint excess (<= 0 when feasible).

    """

    label: str
    cost: np.ndarray
    terms: dict[str, np.ndarray]
    per_joint: dict[str, np.ndarray]
    diverged: np.ndarray
    feasible: bool
    violation: float

    def paired(
        self, other: Evaluation, term: str = "cost", *, level: float = 0.95, n_boot: int = 10_000,
        seed: int = 0,
    ) -> dict[str, float]:  # fmt: skip
        """Mean of (self - other) over the shared conditions with a bootstrap interval.

        ``term`` is ``"cost"`` or a term name. The conditions must be the same runs (same
        plants, starts and noise): the differences are paired. Percentile bootstrap with
        ``n_boot`` resamples from ``numpy.random.default_rng(seed)``.

        Returns ``mean``, ``low``, ``high``, ``base`` (the mean of ``other``), ``relative``
        (mean / base) and ``n`` (conditions).
        """
        if term != "cost" and term not in self.terms:
            raise ConfigurationError(
                f"term must be 'cost' or one of {sorted(self.terms)}; got {term!r}"
            )
        a = self.cost if term == "cost" else self.terms[term]
        b = other.cost if term == "cost" else other.terms[term]
        if a.shape != b.shape:
            raise ConfigurationError(
                f"paired comparison needs the same conditions; got {a.size} and {b.size}"
            )
        if not 0 < level < 1:
            raise ConfigurationError(f"level must be in (0, 1); got {level!r}")
        d = a - b
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, d.size, size=(int(n_boot), d.size))
        boot = d[idx].mean(axis=1)
        lo, hi = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
        base = float(np.mean(b))
        return {
            "mean": float(d.mean()),
            "low": float(lo),
            "high": float(hi),
            "base": base,
            "relative": float(d.mean() / base) if base != 0 else math.nan,
            "n": int(d.size),
        }

    @classmethod
    def concat(cls, evaluations: list[Evaluation], label: str | None = None) -> Evaluation:
        """Return one evaluation of all their conditions, in order (feasible if all are).

        Raises:
            ConfigurationError: an empty list.

        """
        if not evaluations:
            raise ConfigurationError("concat needs at least one Evaluation; got none")
        ev = evaluations
        return cls(
            label=" + ".join(e.label for e in ev) if label is None else str(label),
            cost=np.concatenate([e.cost for e in ev]),
            terms={k: np.concatenate([e.terms[k] for e in ev]) for k in ev[0].terms},
            per_joint={k: np.concatenate([e.per_joint[k] for e in ev]) for k in ev[0].per_joint},
            diverged=np.concatenate([e.diverged for e in ev]),
            feasible=all(e.feasible for e in ev),
            violation=max(e.violation for e in ev),
        )

    def plot(self, terms: Any = None) -> Any:
        """Cost and terms per condition as bars; returns the matplotlib Figure.

        See :func:`~puma_fuzzy.viz.study_plots.plot_evaluation` (``terms``: which to show).
        """
        from ..viz.study_plots import plot_evaluation

        return plot_evaluation(self, terms)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "label": self.label,
            "cost": self.cost.tolist(),
            "cost_mean": float(self.cost.mean()),
            "terms_mean": {k: float(v.mean()) for k, v in self.terms.items()},
            "per_joint_mean": {k: v.mean(axis=0).tolist() for k, v in self.per_joint.items()},
            "diverged": int(self.diverged.sum()),
            "feasible": bool(self.feasible),
            "violation": float(self.violation) if math.isfinite(self.violation) else None,
        }


def evaluate(
    family: Family,
    nominal: Any,
    params: dict[str, Any],
    conditions: Conditions,
    cost: Cost,
    controller_options: dict[str, Any] | None = None,
) -> Evaluation:
    """Evaluate ONE candidate (parameters as scalars or (n,) arrays) on ``conditions``."""
    n = int(nominal.nv)
    P = {k: np.broadcast_to(np.asarray(v, dtype=np.float64), (n,))[None, :].copy()
         for k, v in params.items() if k not in family.fixed}  # fmt: skip
    out = evaluate_candidates(family, nominal, P, conditions, cost, controller_options)
    C = conditions.n_conditions
    # the cost of each condition alone: evaluate with C "candidates" of one condition each
    per_cond = cost.evaluate(
        {k: v.reshape(C, 1, n) for k, v in out["per_joint"].items()},
        out["diverged"].reshape(C, 1),
    )
    return Evaluation(
        label=conditions.label,
        cost=per_cond["value"],
        terms={k: v.reshape(C) for k, v in per_cond["terms"].items()},
        per_joint={k: v[0] for k, v in out["per_joint"].items()},
        diverged=out["diverged"][0],
        feasible=bool(out["feasible"][0]),
        violation=float(out["violation"][0]),
    )


@dataclass(frozen=True, eq=False)
class TuningResult:
    """What :func:`tune` found.

    Attributes:
        family: the family's name.
        best_params: name -> (n,) values of the best feasible candidate (fixed ones included).
        best_value: its cost on the tuning conditions.
        best_terms: its term means.
        trials: one dict per candidate: ``number``, ``params``, ``value``, ``terms``,
            ``feasible``, ``violation``.
        held_out: :class:`Evaluation` of the winner on the held-out conditions, or None.
        settings: sampler, seed, budget, batch size, cost, conditions.

    """

    family: str
    best_params: dict[str, np.ndarray]
    best_value: float
    best_terms: dict[str, float]
    trials: list[dict[str, Any]]
    held_out: Evaluation | None
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        """Whether any candidate met the constraints."""
        return any(t["feasible"] for t in self.trials)

    def front(self, x: str = "ise", y: str = "variation_rate") -> list[dict[str, Any]]:
        """Feasible trials not dominated in (x, y) (both minimised), sorted by x."""
        from .cost import TERMS

        for name in (x, y):
            if name not in TERMS:
                raise ConfigurationError(f"front terms must be among {list(TERMS)}; got {name!r}")
        pts = [t for t in self.trials if t["feasible"]]
        pts.sort(key=lambda t: (t["terms"][x], t["terms"][y]))
        out, best_y = [], math.inf
        for t in pts:
            if t["terms"][y] < best_y:
                out.append(t)
                best_y = t["terms"][y]
        return out

    def plot_front(self, x: str = "ise", y: str = "variation_rate") -> Any:
        """Every trial in the terms (``x``, ``y``), the front and the winner; the Figure.

        See :func:`~puma_fuzzy.viz.study_plots.plot_tuning_front`.
        """
        from ..viz.study_plots import plot_tuning_front

        return plot_tuning_front(self, x, y)

    def plot(self, x: str = "ise", y: str = "variation_rate") -> Any:
        """Draw the figure of :meth:`plot_front` (every result object has a ``plot()``)."""
        return self.plot_front(x, y)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict with every number."""
        return {
            "family": self.family,
            "best_params": {k: v.tolist() for k, v in self.best_params.items()},
            "best_value": self.best_value,
            "best_terms": self.best_terms,
            "feasible": self.feasible,
            "trials": [
                {
                    **t,
                    "params": {k: np.asarray(v).tolist() for k, v in t["params"].items()},
                    "violation": t["violation"] if math.isfinite(t["violation"]) else None,
                }
                for t in self.trials
            ],  # fmt: skip
            "held_out": None if self.held_out is None else self.held_out.to_dict(),
            "settings": self.settings,
        }

    def save_json(self, path: str | Path) -> Path:
        """Write :meth:`to_dict` to ``path`` (atomically)."""
        from .._files import atomic_write_text

        p = Path(path)
        atomic_write_text(p, strict_json(self.to_dict(), indent=1))
        return p

    def __repr__(self) -> str:
        ho = "" if self.held_out is None else f", held-out cost {self.held_out.cost.mean():.4g}"
        return (
            f"TuningResult({self.family!r}, {len(self.trials)} trials, best {self.best_value:.4g}"
            f"{ho}; .best_params, .trials, .front(), .held_out)"
        )


class TuningInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`tune`; ``.result`` is the TuningResult of the finished batches."""

    def __init__(self, result: TuningResult | None):
        done = 0 if result is None else len(result.trials)
        super().__init__(f"tuning interrupted after {done} evaluated candidates; see .result")
        self.result = result


#: Most candidates one :func:`tune` call evaluates (see the ConfigurationError it raises).
MAX_TRIALS = 10_000


# ---- the optimiser loop ------------------------------------------------------------------------
def _optuna() -> Any:
    try:
        import optuna
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise MissingDependencyError(
            "tune needs optuna, the optional extra [tune]: pip install 'puma_fuzzy[tune]'"
        ) from exc
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _sampler(optuna: Any, name: str, seed: int, batch_size: int) -> Any:
    if name not in SAMPLERS:
        raise ConfigurationError(f"sampler must be one of {SAMPLERS}; got {name!r}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # optuna's ExperimentalWarning on these options
        if name == "tpe":
            return optuna.samplers.TPESampler(
                seed=seed, multivariate=True, constant_liar=True,
                n_startup_trials=max(10, batch_size),
            )  # fmt: skip
        if name == "cmaes":
            try:
                import cmaes  # noqa: F401
            except ImportError as exc:  # pragma: no cover - depends on the install
                raise MissingDependencyError(
                    "sampler='cmaes' needs the cmaes package, part of the extra [tune]: "
                    "pip install 'puma_fuzzy[tune]'"
                ) from exc
            return optuna.samplers.CmaEsSampler(seed=seed, popsize=batch_size)
        return optuna.samplers.RandomSampler(seed=seed)


def _distributions(optuna: Any, family: Family, n: int) -> dict[str, Any]:
    out = {}
    for name, p in family.space.items():
        dist = optuna.distributions.FloatDistribution(p.low, p.high, log=p.log, step=p.step)
        for key in [f"{name}[{j}]" for j in range(n)] if p.per_joint else [name]:
            out[key] = dist
    return out


def _params(family: Family, values: list[dict[str, float]], n: int) -> dict[str, np.ndarray]:
    """Trial values -> name -> (K, n)."""
    out = {}
    for name, p in family.space.items():
        if p.per_joint:
            out[name] = np.array([[v[f"{name}[{j}]"] for j in range(n)] for v in values])
        else:
            out[name] = np.array([[v[name]] * n for v in values])
    return out


def tune(
    family: Family,
    nominal: Any,
    conditions: Conditions,
    cost: Cost | None = None,
    *,
    n_trials: int = 96,
    batch_size: int = 24,
    sampler: str = "tpe",
    seed: int = 0,
    held_out: Conditions | None = None,
    controller_options: dict[str, Any] | None = None,
    initial: list[dict[str, Any]] | None = None,
    executor: Any = None,
    chunk_size: int | None = None,
    progress: bool | None = None,
) -> TuningResult:
    """Optimise ``family``'s parameters for ``cost`` on ``conditions``.

    Args:
        family: a :class:`~puma_fuzzy.studies.families.Family`.
        nominal: the controller's model (Robot).
        conditions: the tuning :class:`~puma_fuzzy.studies.conditions.Conditions`.
        cost: a :class:`~puma_fuzzy.studies.cost.Cost` (default ISE).
        n_trials: candidates in all (rounded up to whole batches).
        batch_size: candidates per batch (rows: batch_size x C).
        sampler: ``"tpe"``, ``"cmaes"`` or ``"random"``.
        seed: the sampler's seed.
        held_out: conditions to run the winner on afterwards (e.g. new plants, other starts,
            a longer run).
        controller_options: common controller settings (e.g. ``{"torque_limit": "urdf"}``).
        initial: candidates to try first (name -> value dicts, enqueued in the first batch).
        executor: run chunks of candidates on anything with ``submit(fn, *args)``.
        chunk_size: candidates per executor task (default: the whole batch).
        progress: a progress bar over batches (None: when there are more than 4).

    Raises:
        ConfigurationError: bad budget, sampler or family; no feasible candidate at all is
            not an error (``TuningResult.feasible`` is False).
        MissingDependencyError: optuna (or cmaes) is not installed.

    """
    optuna = _optuna()
    if not isinstance(family, Family):
        raise ConfigurationError(
            f"family must be a puma_fuzzy.studies.families.Family (FixedGains, FuzzyFamily, "
            f"RampFamily or a subclass); got {family!r}"
        )
    if not family.space:
        raise ConfigurationError(f"{family!r} has no tuned Param: nothing to tune")
    if not isinstance(conditions, Conditions):
        raise ConfigurationError(
            f"conditions must be Conditions (Conditions.make); got {conditions!r}"
        )
    cost = Cost() if cost is None else cost
    n = int(nominal.nv)
    cost.check(n)
    n_trials = whole_number("n_trials", n_trials, 1)
    if n_trials > MAX_TRIALS:
        raise ConfigurationError(
            f"n_trials={n_trials} exceeds MAX_TRIALS={MAX_TRIALS} (puma_fuzzy.studies.tune): "
            "optuna's samplers slow down with the square of the history (TPE: 4,800 trials "
            "cost 200 s of sampling alone on this project's 2-core machine, 10,000 about 15 "
            "min, 100,000 would take a day); split the budget into several tune() runs with "
            "different seeds"
        )
    batch_size = whole_number("batch_size", batch_size, 1)
    if seed is not None and (
        isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**32
    ):
        raise ConfigurationError(
            f"seed={seed!r} must be a whole number in [0, 2**32 - 1] (the sampler's seed), "
            "or None for a random one; e.g. seed=0"
        )
    n_batches = -(-n_trials // batch_size)
    options = dict(controller_options or {})
    dists = _distributions(optuna, family, n)
    study = optuna.create_study(
        direction="minimize", sampler=_sampler(optuna, sampler, seed, batch_size)
    )
    if initial is not None and not isinstance(initial, (list, tuple)):
        raise ConfigurationError(
            f"initial must be a list of candidates (dicts: parameter name -> value); got "
            f"{initial!r}"
        )
    flat = [_flat(family, cand, n, i) for i, cand in enumerate(initial or [])]
    for cand in flat:
        study.enqueue_trial(cand)
    trials: list[dict[str, Any]] = []
    show = None if (progress is None and n_batches > 4) else bool(progress)
    from .._progress import progress_bar

    bar = progress_bar(show, total=n_batches, desc=f"tune {family.name}", unit="batch")
    try:
        for _ in range(n_batches):
            asked = [study.ask(dists) for _ in range(batch_size)]
            params = _params(family, [t.params for t in asked], n)
            # candidates that share a block (e.g. a fuzzy system) next to each other
            key = family.group_key(family.complete(params, batch_size, n))
            order = np.arange(batch_size) if key is None else np.argsort(key, kind="stable")
            res = _evaluate(
                family, nominal, {k: v[order] for k, v in params.items()}, conditions, cost,
                options, executor, chunk_size,
            )  # fmt: skip
            row_of = np.empty_like(order)
            row_of[order] = np.arange(batch_size)
            for i, trial in enumerate(asked):
                r = int(row_of[i])
                study.tell(trial, float(res["value"][r]))
                trials.append(
                    {
                        "number": trial.number,
                        "params": {k: params[k][i].copy() for k in params},
                        "value": float(res["value"][r]),
                        "terms": {k: float(v[r]) for k, v in res["terms"].items()},
                        "feasible": bool(res["feasible"][r]),
                        "violation": float(res["violation"][r]),
                    }
                )
            if bar is not None:
                bar.update(1)
    except KeyboardInterrupt as exc:
        partial = _result(family, trials, n, None, {}) if trials else None
        raise TuningInterrupted(partial) from exc
    except WorkersLost as exc:  # a dead worker: the finished batches, as for Ctrl-C
        exc.partial = _result(family, trials, n, None, {}) if trials else None
        raise
    finally:
        if bar is not None:
            bar.close()
    settings = {
        "sampler": sampler,
        "seed": seed,
        "n_trials": n_batches * batch_size,
        "batch_size": batch_size,
        "cost": {"terms": dict(cost.terms), "scales": dict(cost.scales)},
        "conditions": conditions.describe(),
        "held_out": None if held_out is None else held_out.describe(),
        "space": {k: vars(p).copy() for k, p in family.space.items()},
        "fixed": {k: v.tolist() for k, v in family.fixed.items()},
    }
    result = _result(family, trials, n, None, settings)
    if held_out is None:
        return result
    ho = evaluate(family, nominal, result.best_params, held_out, cost, options)
    return replace(result, held_out=ho)


def _result(
    family: Family, trials: list[dict[str, Any]], n: int, held_out: Evaluation | None,
    settings: dict[str, Any],
) -> TuningResult:  # fmt: skip
    """Return the TuningResult of ``trials``: the best feasible (else the least infeasible)."""
    feasible = [t for t in trials if t["feasible"]]
    best = min(feasible or trials, key=lambda t: (t["value"], t["number"]))
    best_params = {
        **{k: np.asarray(v) for k, v in best["params"].items()},
        **{k: np.broadcast_to(v, (n,)).copy() for k, v in family.fixed.items()},
    }
    return TuningResult(
        family=family.name,
        best_params=best_params,
        best_value=float(best["value"]),
        best_terms=dict(best["terms"]),
        trials=trials,
        held_out=held_out,
        settings=settings,
    )


def _flat(family: Family, cand: dict[str, Any], n: int, index: int = 0) -> dict[str, float]:
    """Map a candidate (name -> scalar or (n,)) to optuna's flat parameter names.

    Raises ConfigurationError for a missing parameter, a value that is not finite numbers
    of shape () or (n,), or one outside its Param's [low, high].
    """
    where = f"initial[{index}]"
    if not isinstance(cand, dict):
        raise ConfigurationError(f"{where} must be a dict of parameter name -> value; got {cand!r}")
    unknown = sorted(set(cand) - set(family.space))
    if unknown:
        raise ConfigurationError(
            f"{where} names {unknown}, not tuned parameters of this family "
            f"({sorted(family.space)}); remove them (fixed values belong to the family)"
        )
    out = {}
    for name, p in family.space.items():
        if name not in cand:
            raise ConfigurationError(
                f"{where} lacks {name!r}; give every tuned parameter ({sorted(family.space)})"
            )
        raw = cand[name]
        try:
            arr = np.asarray(raw, dtype=np.float64)
            v = np.broadcast_to(arr, (n,))
        except (TypeError, ValueError):
            raise ConfigurationError(
                f"{where}[{name!r}] = {raw!r} must be a number or {n} numbers (one per joint)"
            ) from None
        if not np.isfinite(v).all():
            raise ConfigurationError(
                f"{where}[{name!r}] = {raw!r} must be finite (no NaN or inf); give a value in "
                f"[{p.low:g}, {p.high:g}]"
            )
        if p.per_joint or arr.ndim == 0:
            used = v if p.per_joint else v[:1]
        else:  # a shared Param given per joint: every entry must be the same value
            if not (v == v[0]).all():
                raise ConfigurationError(
                    f"{where}[{name!r}] = {raw!r}: {name} is one shared value "
                    "(Param(per_joint=False)); give one number"
                )
            used = v[:1]
        bad = (used < p.low) | (used > p.high)
        if bad.any():
            raise ConfigurationError(
                f"{where}[{name!r}] = {raw!r} lies outside its Param's bounds "
                f"[{p.low:g}, {p.high:g}]; move it inside, or widen the Param"
            )
        if p.per_joint:
            out.update({f"{name}[{j}]": float(v[j]) for j in range(n)})
        else:
            out[name] = float(v[0])
    return out
