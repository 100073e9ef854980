"""Linguistic variables, rules and the Mamdani :class:`FuzzySystem`.

Inference (Mamdani): for an input vector x,

    mu_{v,s} = mu_s(x_v)                        fuzzification
    w_r = weight_r * AND_v mu_{v, s_r(v)}       AND = min (or product)
    W_k = max over rules r with consequent k of w_r
    A(y) = max_k min(W_k, mu_k(y))              implication = min (clipping), aggregation = max
    u = int y A(y) dy / int A(y) dy             centroid (default, exact)

The system is compiled once into flat arrays that numba kernels evaluate for a whole
batch in one call (see ``kernels.py``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from ..errors import FuzzyError, InputError
from . import kernels as K
from . import table as _table
from .sets import Gaussian, MembershipFunction

#: batches at least this large run on all numba threads
PARALLEL_THRESHOLD = 4096


@dataclass(frozen=True)
class FuzzyVariable:
    """A linguistic variable: a name, a bounded universe [lo, hi] and named fuzzy sets.

    Attributes:
        name: variable name (used by rules).
        universe: (lo, hi), lo < hi, both finite.
        sets: mapping set name -> :class:`MembershipFunction` (order kept).

    """

    name: str
    universe: tuple[float, float]
    sets: Mapping[str, MembershipFunction] = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise FuzzyError(f"variable name must be a non-empty string; got {self.name!r}")
        try:
            lo, hi = (float(v) for v in self.universe)
        except (TypeError, ValueError) as exc:
            raise FuzzyError(
                f"universe of {self.name!r} must be a pair (lo, hi); got {self.universe!r}"
            ) from exc
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
            raise FuzzyError(
                f"universe of {self.name!r} must be finite with min < max; got ({lo}, {hi}). "
                "Give the bounds in increasing order, e.g. (-1, 1)"
            )
        object.__setattr__(self, "universe", (lo, hi))
        sets = dict(self.sets)
        if not sets:
            raise FuzzyError(f"variable {self.name!r} has no fuzzy sets; give at least one")
        for sname, mf in sets.items():
            if not isinstance(mf, MembershipFunction):
                raise FuzzyError(
                    f"set {sname!r} of {self.name!r} must be a MembershipFunction "
                    f"(Triangular, Trapezoidal, Gaussian); got {mf!r}"
                )
            if mf.piecewise_linear:
                _, ys = mf.restricted(lo, hi)
                if not np.any(ys > 0):
                    raise FuzzyError(
                        f"set {sname!r} of {self.name!r} is zero over the whole universe "
                        f"({lo}, {hi}); move it inside the universe"
                    )
        object.__setattr__(self, "sets", MappingProxyType(sets))

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as the constructor call (a MappingProxyType does not pickle)."""
        return (type(self), (self.name, self.universe, dict(self.sets)))

    @property
    def set_names(self) -> tuple[str, ...]:
        """Names of the sets, in order."""
        return tuple(self.sets)

    def membership(self, set_name: str, x: Any) -> np.ndarray:
        """Mu of one set at x (clipped to the universe), numpy-vectorised."""
        lo, hi = self.universe
        return self.sets[set_name](np.clip(np.asarray(x, dtype=np.float64), lo, hi))

    def uncovered_points(self) -> np.ndarray:
        """Points of the universe where every set is zero (empty when covered).

        Checked exactly for piecewise-linear sets: all vertices and the midpoints between
        consecutive vertices (a polyline is zero on a segment iff it is zero there).
        """
        lo, hi = self.universe
        vertices = [lo, hi]
        for mf in self.sets.values():
            if not mf.piecewise_linear:
                return np.empty(0)  # a Gaussian is positive everywhere
            xs, _ = mf.restricted(lo, hi)
            vertices.extend(xs.tolist())
        pts = np.unique(vertices)
        probe = np.unique(np.concatenate([pts, 0.5 * (pts[1:] + pts[:-1])]))
        total = np.zeros_like(probe)
        for mf in self.sets.values():
            total = np.maximum(total, mf(probe))
        return probe[total <= 0]


@dataclass(frozen=True)
class Rule:
    """``if x_1 is A_1 and ... then y is B`` (with an optional weight in (0, 1]).

    Attributes:
        antecedent: mapping input-variable name -> set name (variables left out do not
            matter for this rule).
        consequent: output set name.
        weight: multiplies the firing strength.

    """

    antecedent: Mapping[str, str]
    consequent: str
    weight: float = 1.0

    def __post_init__(self):
        ante = dict(self.antecedent)
        if not ante:
            raise FuzzyError(f"rule -> {self.consequent!r} has an empty antecedent")
        object.__setattr__(self, "antecedent", MappingProxyType(ante))
        w = float(self.weight)
        if not (0.0 < w <= 1.0):
            raise FuzzyError(f"rule weight must be in (0, 1]; got {self.weight!r}")
        object.__setattr__(self, "weight", w)

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as the constructor call (a MappingProxyType does not pickle)."""
        return (type(self), (dict(self.antecedent), self.consequent, self.weight))

    def __str__(self) -> str:
        cond = " and ".join(f"{v} is {s}" for v, s in self.antecedent.items())
        return f"if {cond} then {self.consequent}" + (
            f" (weight {self.weight:g})" if self.weight != 1.0 else ""
        )


def rules_from_table(
    input1: FuzzyVariable, input2: FuzzyVariable, table: Sequence[Sequence[str]]
) -> list[Rule]:
    """Rules of a two-input table: row i = set i of input1, column j = set j of input2.

    ``table[i][j]`` is the output set name (``None`` or ``""`` leaves the cell empty).
    """
    rows, cols = input1.set_names, input2.set_names
    if len(table) != len(rows) or any(len(r) != len(cols) for r in table):
        shape = (len(table), [len(r) for r in table])
        raise FuzzyError(
            f"rule table must be {len(rows)} x {len(cols)} ({input1.name} sets x "
            f"{input2.name} sets); got rows/cols {shape}"
        )
    return [
        Rule({input1.name: rows[i], input2.name: cols[j]}, cell)
        for i, j in itertools.product(range(len(rows)), range(len(cols)))
        if (cell := table[i][j])
    ]


class FuzzySystem:
    """A Mamdani fuzzy inference system with one output, compiled for numba.

    Args:
        inputs: input variables (order = the last axis of ``x``).
        output: output variable.
        rules: rules referring to those variables by name.
        and_method: ``"min"`` (default) or ``"prod"``.
        defuzzification: ``"centroid"`` (default), ``"bisector"``, ``"mom"``, ``"som"``,
            ``"lom"``.
        n_points: None (default) computes the centroid exactly; an integer >= 2 samples
            the output universe at that many evenly spaced points (scikit-fuzzy's and
            MATLAB's way; required for the other methods, default 1001 for them).
        clip_inputs: clip inputs to their universes (default); False raises InputError.
        empty_value: value returned when no rule fires; None (default) raises FuzzyError.
        tabulate: for a one-input system with the exact centroid and piecewise-linear
            sets, precompute u(x) as exact piecewise rational S(x)/A(x) (see
            ``table.py``; ~10x faster, same values to ~1e-13). False keeps the general
            kernel. Ignored (general kernel) when not applicable, or when the table would
            cost too much to build (many irregular sets; bounded by ``table.MAX_CANDIDATES``,
            ``MAX_PIECES``, ``MAX_WORK``); see :attr:`tabulated` and :attr:`tabulation`.

    Attributes:
        tabulation: one sentence saying which kernel :meth:`evaluate` uses and why, e.g.
            ``"table of 8 pieces"`` or ``"general exact kernel: 31204 pieces ... exceed
            MAX_PIECES ..."``.

    Raises:
        FuzzyError: unknown names in rules, an input variable whose sets leave part of
            its universe uncovered, Gaussian output sets with the exact centroid, ...

    """

    def __init__(
        self,
        inputs: Sequence[FuzzyVariable],
        output: FuzzyVariable,
        rules: Sequence[Rule],
        *,
        and_method: str = "min",
        defuzzification: str = "centroid",
        n_points: int | None = None,
        clip_inputs: bool = True,
        empty_value: float | None = None,
        tabulate: bool = True,
    ):
        self.inputs = tuple(inputs)
        self.output = output
        self.rules = tuple(rules)
        if not self.inputs:
            raise FuzzyError("a FuzzySystem needs at least one input variable")
        for v in (*self.inputs, output):
            if not isinstance(v, FuzzyVariable):
                raise FuzzyError(f"inputs and output must be FuzzyVariable; got {v!r}")
        names = [v.name for v in self.inputs]
        if len(set(names)) != len(names):
            raise FuzzyError(f"input variable names must be distinct; got {names}")
        if not self.rules:
            raise FuzzyError("a FuzzySystem needs at least one rule")
        for r, rule in enumerate(self.rules):
            if not isinstance(rule, Rule):
                raise FuzzyError(
                    f"rule {r} must be a Rule, e.g. Rule({{'e': 'N'}}, 'N'); got {rule!r}"
                )
        if and_method not in ("min", "prod"):
            raise FuzzyError(f"and_method must be 'min' or 'prod'; got {and_method!r}")
        methods = ("centroid", "bisector", "mom", "som", "lom")
        if defuzzification not in methods:
            raise FuzzyError(f"defuzzification must be one of {methods}; got {defuzzification!r}")
        if n_points is None and defuzzification != "centroid":
            n_points = 1001
        if n_points is not None and (
            isinstance(n_points, bool)
            or not isinstance(n_points, (int, np.integer))
            or n_points < 2
        ):
            raise FuzzyError(f"n_points must be None (exact) or an integer >= 2; got {n_points!r}")
        if empty_value is not None and not math.isfinite(float(empty_value)):
            raise FuzzyError(f"empty_value must be finite or None; got {empty_value!r}")
        self.and_method = and_method
        self.defuzzification = defuzzification
        self.n_points = None if n_points is None else int(n_points)
        self.clip_inputs = bool(clip_inputs)
        self.empty_value = None if empty_value is None else float(empty_value)
        for v in self.inputs:
            bad = v.uncovered_points()
            if bad.size:
                raise FuzzyError(
                    f"the sets of input {v.name!r} leave part of its universe {v.universe} "
                    f"uncovered (all memberships 0 at x = {bad[0]:g}); an input there fires "
                    "no rule. Add or widen a set so that every point has membership > 0"
                )
        self._F, self._I = self._compile()
        self._I_general = self._I  # the general kernel's arrays (the oracle of the table)
        tab = None
        if not tabulate:
            self.tabulation = "general exact kernel: tabulate=False"
        elif not _table.eligible(self):
            self.tabulation = (
                "general kernel: a table needs one input, the exact centroid and "
                "piecewise-linear sets"
            )
        else:
            tab, self.tabulation = _table.build(self, self._F, self._I)
        if tab is not None:
            self._F, self._I = _table.attach(self._F, self._I, tab)
        self._frozen = True

    def __setattr__(self, name, value):
        if getattr(self, "_frozen", False):
            raise AttributeError(
                f"FuzzySystem is immutable (its compiled arrays would go stale); build a new "
                f"one instead of setting {name!r}"
            )
        object.__setattr__(self, name, value)

    # ---- compilation -----------------------------------------------------------
    def _compile(self) -> tuple[np.ndarray, np.ndarray]:
        fl: list[np.ndarray] = []
        il: list[np.ndarray] = []
        header = np.zeros(K.HEADER, dtype=np.int64)
        sizes = {"F": 0, "I": K.HEADER}

        def put_f(slot, arr):
            arr = np.asarray(arr, dtype=np.float64).ravel()
            offset = sizes["F"]
            if slot is not None:
                header[slot] = offset
            fl.append(arr)
            sizes["F"] += arr.size
            return offset

        def put_i(slot, arr):
            arr = np.asarray(arr, dtype=np.int64).ravel()
            header[slot] = sizes["I"]
            il.append(arr)
            sizes["I"] += arr.size

        # inputs
        set_index: dict[tuple[str, str], int] = {}
        setoff: list[int] = []
        nsets: list[int] = []
        kinds: list[int] = []
        bpoff: list[int] = []
        bpn: list[int] = []
        bx: list[np.ndarray] = []
        by: list[np.ndarray] = []
        g = 0
        for v in self.inputs:
            lo, hi = v.universe
            setoff.append(g)
            nsets.append(len(v.sets))
            for sname, mf in v.sets.items():
                set_index[(v.name, sname)] = g
                g += 1
                bpoff.append(sum(len(a) for a in bx))
                if isinstance(mf, Gaussian):
                    xs, ys = np.array([mf.mean, mf.sigma]), np.zeros(2)
                    kinds.append(1)
                else:
                    xs, ys = mf.restricted(lo, hi)
                    kinds.append(0)
                bpn.append(len(xs))
                bx.append(xs)
                by.append(ys)
        header[K.N_IN] = len(self.inputs)
        header[K.N_SETS] = g
        header[K.N_GAUSS] = sum(kinds)
        put_i(K.O_IN_SETOFF, setoff)
        put_i(K.O_IN_NSETS, nsets)
        put_i(K.O_KIND, kinds)
        put_i(K.O_BPOFF, bpoff)
        put_i(K.O_BPN, bpn)
        put_f(K.F_IN_LO, [v.universe[0] for v in self.inputs])
        put_f(K.F_IN_HI, [v.universe[1] for v in self.inputs])
        put_f(K.F_BPX, np.concatenate(bx))
        put_f(K.F_BPY, np.concatenate(by))
        # per-input elementary intervals: every set linear on each, point values at ends
        nivs, bnds, tabs = [], [], []
        for v in self.inputs:
            lo, hi = v.universe
            pl = [mf.restricted(lo, hi) if mf.piecewise_linear else None for mf in v.sets.values()]
            bounds = np.unique(np.concatenate([[lo, hi]] + [p[0] for p in pl if p is not None]))
            niv, ns = len(bounds) - 1, len(pl)
            ya, sl = np.zeros((niv, ns)), np.zeros((niv, ns))
            pv = np.zeros((niv + 1, ns))
            for j, (mf, p) in enumerate(zip(v.sets.values(), pl, strict=True)):
                if p is None:
                    continue
                y0, y1 = _lines(p[0], p[1], bounds)
                ya[:, j] = y0
                sl[:, j] = (y1 - y0) / (bounds[1:] - bounds[:-1])
                pv[:, j] = mf(bounds)
            nivs.append(niv)
            bnds.append(bounds)
            tabs.append(np.concatenate([ya.ravel(), sl.ravel(), pv.ravel()]))
        put_i(K.O_IN_NIV, nivs)
        put_i(K.O_IN_BND, [put_f(None, b) for b in bnds])
        put_i(K.O_IN_TAB, [put_f(None, t) for t in tabs])

        # rules
        out_names = self.output.set_names
        in_pos = {v.name: i for i, v in enumerate(self.inputs)}
        ante = -np.ones((len(self.rules), len(self.inputs)), dtype=np.int64)
        cons, weights = [], []
        for r, rule in enumerate(self.rules):
            for vname, sname in rule.antecedent.items():
                if vname not in in_pos:
                    raise FuzzyError(
                        f"rule {r} ({rule}) names input {vname!r}; the inputs are {list(in_pos)}"
                    )
                if (vname, sname) not in set_index:
                    raise FuzzyError(
                        f"rule {r} ({rule}) names set {sname!r} of {vname!r}; its sets are "
                        f"{list(self.inputs[in_pos[vname]].set_names)}"
                    )
                ante[r, in_pos[vname]] = set_index[(vname, sname)]
            if rule.consequent not in out_names:
                raise FuzzyError(
                    f"rule {r} ({rule}) concludes {rule.consequent!r}; the output "
                    f"{self.output.name!r} has sets {list(out_names)}"
                )
            cons.append(out_names.index(rule.consequent))
            weights.append(rule.weight)
        header[K.N_RULES] = len(self.rules)
        header[K.AND_OP] = 1 if self.and_method == "prod" else 0
        put_i(K.O_ANTE, ante)
        put_i(K.O_CONS, cons)
        put_f(K.F_RW, weights)

        # output
        lo, hi = self.output.universe
        Kn = len(out_names)
        header[K.N_OUT] = Kn
        mfs = list(self.output.sets.values())
        exact = self.n_points is None
        if exact:
            gauss = [n for n, mf in self.output.sets.items() if not mf.piecewise_linear]
            if gauss:
                raise FuzzyError(
                    f"the exact centroid needs piecewise-linear output sets; {gauss} of "
                    f"{self.output.name!r} are Gaussian. Use Triangular/Trapezoidal sets or "
                    "a discretised centroid (n_points=1001)"
                )
            header[K.METHOD] = 0
            bounds, ya, yb, actoff, act = _elementary_intervals(mfs, lo, hi)
            header[K.N_IV] = len(bounds) - 1
            live = (ya > 0) | (yb > 0)  # (n_iv, K)
            iv0 = [int(np.argmax(live[:, k])) for k in range(Kn)]
            iv1 = [int(len(live) - np.argmax(live[::-1, k])) for k in range(Kn)]
            m = max(np.diff(actoff).max(), 1)
            header[K.MAX_CAND] = m * m + m * (m - 1) // 2 + 1  # level hits, crossings, end
        else:
            method = "centroid_grid" if self.defuzzification == "centroid" else self.defuzzification
            header[K.METHOD] = K.METHODS[method]
            bounds, ya, yb = np.array([lo, hi]), np.zeros((1, Kn)), np.zeros((1, Kn))
            actoff, act = np.array([0, 0]), np.zeros(1)
            header[K.N_IV] = 0
            header[K.MAX_CAND] = 1
            iv0 = iv1 = [0] * Kn
        put_f(K.F_IVX, bounds)
        put_f(K.F_YA, ya)
        put_f(K.F_YB, yb)
        put_f(K.F_YD, yb - ya)
        slope = yb - ya
        # 1/slope, 0 for flat lines (a tiny floor keeps the kernel's products finite)
        put_f(
            K.F_YINV, np.divide(1.0, slope, out=np.zeros_like(slope), where=np.abs(slope) > 1e-200)
        )
        put_i(K.O_ACTOFF, actoff)
        put_i(K.O_ACT, act)
        put_i(K.O_IV0, iv0)
        put_i(K.O_IV1, iv1)
        put_f(K.F_XS, _crossings(ya, yb, actoff, act))
        grid = self.grid
        header[K.N_GRID] = 0 if grid is None else grid.size
        if grid is None:
            put_f(K.F_GRID, [0.0])
            put_f(K.F_GMU, [0.0])
        else:
            put_f(K.F_GRID, grid)
            put_f(K.F_GMU, np.stack([mf(grid) for mf in mfs]))
        header[K.CLIP] = int(self.clip_inputs)
        header[K.HAS_EMPTY] = int(self.empty_value is not None)
        put_f(K.F_EMPTY, [0.0 if self.empty_value is None else self.empty_value])
        F = np.concatenate(fl)
        Iarr = np.concatenate([header, *il])
        F.setflags(write=False)
        Iarr.setflags(write=False)
        return F, Iarr

    # ---- properties ------------------------------------------------------------
    def kernel_arrays(self, *, tabulated: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Return the compiled (F, I) arrays the numba kernels read (read-only).

        ``tabulated=False`` gives the general exact kernel's index array (same F).
        """
        return self._F, (self._I if tabulated else self._I_general)

    @property
    def tabulated(self) -> bool:
        """True when :meth:`evaluate` uses the exact piecewise-rational table (one input)."""
        return int(self._I[K.T_N]) > 0

    @property
    def table_breakpoints(self) -> np.ndarray | None:
        """Piece boundaries x_i of the table (input units), None when not tabulated."""
        return _table.breakpoints(self._F, self._I)

    @property
    def n_inputs(self) -> int:
        """Number of input variables."""
        return len(self.inputs)

    @property
    def grid(self) -> np.ndarray | None:
        """Sample points of the output universe (None for the exact centroid)."""
        if self.n_points is None:
            return None
        lo, hi = self.output.universe
        return np.linspace(lo, hi, self.n_points)

    def __repr__(self) -> str:
        how = "exact" if self.n_points is None else f"{self.n_points} points"
        return (
            f"FuzzySystem(inputs={[v.name for v in self.inputs]}, output={self.output.name!r}, "
            f"{len(self.rules)} rules, and={self.and_method}, "
            f"{self.defuzzification} ({how}))"
        )

    # ---- evaluation ------------------------------------------------------------
    def _as_batch(self, x: Any) -> tuple[np.ndarray, tuple[int, ...]]:
        try:
            arr = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputError(
                f"x must be numeric with shape (..., {self.n_inputs}); got {x!r}"
            ) from exc
        if arr.ndim == 0 and self.n_inputs == 1:
            arr = arr.reshape(1)
        if arr.ndim == 0 or arr.shape[-1] != self.n_inputs:
            names = [v.name for v in self.inputs]
            raise InputError(
                f"x must have shape (..., {self.n_inputs}) (last axis = inputs {names}); got "
                f"shape {arr.shape}. For one input and many samples use x[..., None]"
            )
        lead = arr.shape[:-1]
        X = np.ascontiguousarray(arr.reshape(-1, self.n_inputs))
        if not X.flags.writeable:  # one array type for the kernels (no extra compilation)
            X = X.copy()
        return X, lead

    def _raise(self, status: int, X: np.ndarray, row: int):
        xs = X[row].tolist()
        if status == 1:
            raise InputError(f"x must be finite; got {xs} at sample {row}")
        if status == 2:
            bad = [
                (v.name, val, v.universe)
                for v, val in zip(self.inputs, xs, strict=True)
                if not (v.universe[0] <= val <= v.universe[1])
            ]
            raise InputError(
                f"input outside its universe at sample {row}: {bad}; keep inputs inside "
                "or build the system with clip_inputs=True"
            )
        raise FuzzyError(
            f"empty aggregate at sample {row} (x = {xs}): no rule fires there, so the "
            "output is undefined. Add rules covering this input or pass empty_value=..."
        )

    def evaluate(self, x: Any) -> np.ndarray | float:
        """Crisp output u for inputs x of shape (..., n_inputs); returns shape (...).

        A scalar is accepted for a one-input system (returns a float).
        """
        X, lead = self._as_batch(x)
        out = np.empty(X.shape[0])
        if X.shape[0] >= PARALLEL_THRESHOLD:
            st, row = K.evaluate_parallel(self._F, self._I, X, out, _n_chunks())
        else:
            st, row = K.evaluate_serial(self._F, self._I, X, out)
        if st != 0:
            self._raise(st, X, row)
        if lead == () and np.ndim(x) == 0:
            return float(out[0])
        return out.reshape(lead)

    __call__ = evaluate

    def _inspect(self, x):
        X, lead = self._as_batch(x)
        N = X.shape[0]
        mu = np.empty((N, int(self._I[K.N_SETS])))
        wr = np.empty((N, len(self.rules)))
        W = np.empty((N, len(self.output.sets)))
        st, row = K.inspect(self._F, self._I, X, mu, wr, W)
        if st != 0:
            self._raise(st, X, row)
        return X, lead, mu, wr, W

    def memberships(self, x: Any) -> dict[str, dict[str, np.ndarray]]:
        """Memberships of every input set: ``{var: {set: array of shape (...)}}``."""
        _, lead, mu, _, _ = self._inspect(x)
        out: dict[str, dict[str, np.ndarray]] = {}
        g = 0
        for v in self.inputs:
            out[v.name] = {}
            for s in v.set_names:
                out[v.name][s] = mu[:, g].reshape(lead)
                g += 1
        return out

    def firing_strengths(self, x: Any) -> np.ndarray:
        """Return the firing strength w_r of every rule, shape (..., n_rules)."""
        _, lead, _, wr, _ = self._inspect(x)
        return wr.reshape(*lead, len(self.rules))

    def output_strengths(self, x: Any) -> dict[str, np.ndarray]:
        """Clipping level W_k of every output set (max over its rules): ``{set: (...)}``."""
        _, lead, _, _, W = self._inspect(x)
        return {s: W[:, k].reshape(lead) for k, s in enumerate(self.output.set_names)}

    def aggregate(self, x: Any, y: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Return the aggregated output set A(y) = max_k min(W_k, mu_k(y)) for ONE input x.

        With ``y=None``: for the exact centroid, the vertices of the piecewise-linear A
        (exact; linear in between); for a discretised method, the grid the method uses
        and A sampled there (the very samples it defuzzifies). With ``y`` given: A(y).
        Returns ``(y, A)``.
        """
        X, lead = self._as_batch(x)
        if X.shape[0] != 1:
            raise InputError(
                f"aggregate takes one input of shape ({self.n_inputs},); got shape "
                f"{(*lead, self.n_inputs)}. Loop over samples for several"
            )
        _, _, _, _, W = self._inspect(X)
        w = np.ascontiguousarray(W[0])
        if y is not None:
            yv = np.asarray(y, dtype=np.float64)
            lo, hi = self.output.universe
            A = np.zeros(yv.shape)
            for k, mf in enumerate(self.output.sets.values()):
                A = np.maximum(A, np.minimum(w[k], mf(np.clip(yv, lo, hi))))
            return yv, np.where((yv < lo) | (yv > hi), 0.0, A)
        if self.n_points is not None:
            agg = np.empty(self.n_points)
            K.aggregate_grid(self._F, self._I, w, agg)
            lo, hi = self.output.universe
            return np.linspace(lo, hi, self.n_points), agg
        size = int(self._I[K.N_IV]) * (int(self._I[K.MAX_CAND]) + 2) + 2
        vx, vy = np.empty(size), np.empty(size)
        nv = K.aggregate_vertices(self._F, self._I, w, vx, vy)
        vx, vy = vx[:nv], vy[:nv]
        keep = np.ones(nv, dtype=bool)
        keep[1:] = (np.diff(vx) != 0) | (np.diff(vy) != 0)
        return vx[keep], vy[keep]

    def output_range(self, n_grid: int = 101) -> tuple[float, float]:
        """(min, max) of the crisp output over the input space, found on a grid.

        The grid holds every vertex of every input set plus ``n_grid`` evenly spaced
        points per input; Mamdani extremes of partitions sit at set peaks, which are in it.
        """
        axes = []
        for v in self.inputs:
            lo, hi = v.universe
            pts = [np.linspace(lo, hi, n_grid)]
            for mf in v.sets.values():
                if isinstance(mf, Gaussian):
                    pts.append(np.array([mf.mean]))
                else:
                    pts.append(mf.restricted(lo, hi)[0])
            ax = np.unique(np.clip(np.concatenate(pts), lo, hi))
            axes.append(ax)
        mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
        u = np.asarray(self.evaluate(mesh))
        return float(u.min()), float(u.max())


def _n_chunks() -> int:
    from numba import get_num_threads

    return 4 * get_num_threads()


def _crossings(ya, yb, actoff, act):
    """Fraction s in [0, 1] where the two active lines of an interval cross (0 if none)."""
    out = np.zeros(max(len(actoff) - 1, 1))
    for i in range(len(actoff) - 1):
        if actoff[i + 1] - actoff[i] != 2:
            continue
        k1, k2 = act[actoff[i]], act[actoff[i] + 1]
        da = ya[i, k1] - ya[i, k2]
        db = yb[i, k1] - yb[i, k2]
        if da * db < 0:
            out[i] = da / (da - db)
    return out


def _lines(xs, ys, bounds):
    """End values (right limit at a, left limit at b) of a polyline on every interval [a, b].

    ``bounds`` holds every vertex of the polyline, so none lies inside an interval.
    """
    a, b = bounds[:-1], bounds[1:]
    j = np.searchsorted(xs, 0.5 * (a + b), side="right")
    x0, x1, y0, y1 = xs[j - 1], xs[j], ys[j - 1], ys[j]
    slope = (y1 - y0) / (x1 - x0)
    return y0 + slope * (a - x0), y0 + slope * (b - x0)


def _elementary_intervals(mfs, lo, hi):
    """Split [lo, hi] at every vertex of the output sets: each set is linear in between.

    Returns bounds (n_iv + 1,), ya, yb (n_iv, K) one-sided end values, and the active
    lists (sets not identically zero on each interval) as offsets + indices.
    """
    polys = [mf.restricted(lo, hi) for mf in mfs]
    bounds = np.unique(np.concatenate([p[0] for p in polys]))
    n_iv = len(bounds) - 1
    ya = np.zeros((n_iv, len(mfs)))
    yb = np.zeros((n_iv, len(mfs)))
    for k, (xs, ys) in enumerate(polys):
        y0, y1 = _lines(xs, ys, bounds)
        ya[:, k] = np.minimum(np.maximum(y0, 0.0), 1.0)
        yb[:, k] = np.minimum(np.maximum(y1, 0.0), 1.0)
    live = (ya > 0) | (yb > 0)
    actoff = np.concatenate([[0], np.cumsum(live.sum(axis=1))])
    act = np.nonzero(live)[1]  # row-major: per interval, set indices ascending
    return bounds, ya, yb, actoff, (act if act.size else np.array([0]))
