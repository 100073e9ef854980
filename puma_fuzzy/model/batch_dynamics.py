r"""Forward and inverse dynamics of B arms with DISTINCT inertial parameters, on Pinocchio.

For each plant b (same kinematic structure, its own masses, centres of mass, inertias,
armature):

.. math::
    \ddot q_b = \mathrm{ABA}_b(q_b, \dot q_b, \tau_b),\qquad
    \tau_b = \mathrm{RNEA}_b(q_b, \dot q_b, \ddot q_b) = M_b(q_b)\ddot q_b + C_b\dot q_b + G_b(q_b)

(rad, rad/s, rad/s^2, N m; no friction: friction is the caller's business).

How (measured on pin 4.1.0, 2 cores, 3-DOF arm, B = 1000; see benchmarks/README.md):

- ``pin.abaInParallel`` / ``pin.rneaInParallel`` pick the ModelPool's model by OpenMP
  THREAD number, not by sample: with a pool of per-sample models and batch > threads the
  result is silently wrong (columns handled by thread t all use model t).
- So the plants are stacked: ``group_size`` independent arms become separate kinematic
  trees under the universe of one ``pin.Model`` (bitwise the same ABA/RNEA as the arm alone:
  the recursions never couple trees). Stacking amortises the Python call (about 5 us per
  call for one arm, under 1 us per arm with 20 arms per model: 420 us for the ABA of 500
  plants against 550 us with 10 arms per model, measured here).
- ``method="openmp"``: groups are handed out ``threads`` at a time to one
  ``abaInParallel(threads, pool, ...)`` call whose pool holds exactly those ``threads``
  stacked models and whose batch is ``threads`` columns, so column t runs on thread t with
  model t: correct by construction, and checked against the serial path at construction
  (a runtime with fewer OpenMP threads than asked would fail that check and fall back).
  About 2x the serial loop on 2 cores. Pinocchio's parallel ABA uses the WORLD convention:
  it differs from ``pin.aba`` (LOCAL) by rounding only (about 1e-16 relative).
- ``method="serial"``: a Python loop over the stacked models with ``pin.aba``/``pin.rnea``;
  ABA in the WORLD convention by default (about 25 % faster than LOCAL here), or
  ``convention="local"``, bitwise equal to ``Robot._aba`` of each plant. RNEA is bitwise
  equal to ``Robot._rnea`` either way.
- ``method="shared"`` (chosen automatically when all plants have the same parameters, as a
  controller's single model does): one pool of identical models, the whole batch in one
  parallel call; here the thread-to-model mapping cannot matter.

The workspace of a ``pin.Data`` grows as nv^3 (about 1.4 MB for 10 arms, 8.5 MB for 20,
1.5 GB for 100), so groups stay small.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from .._validation import state_array
from ..errors import ConfigurationError, ModelError

__all__ = ["BatchDynamics", "stack_models", "default_threads"]

METHODS = ("auto", "openmp", "serial", "shared")


def default_threads() -> int:
    """Cores this process may run on (``os.sched_getaffinity``), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def _signature(model: pin.Model) -> tuple:
    return (
        model.nq,
        model.nv,
        model.njoints,
        tuple(model.parents),
        tuple(j.shortname() for j in model.joints),
    )


def _same_parameters(a: pin.Model, b: pin.Model) -> bool:
    if a is b:
        return True
    if _signature(a) != _signature(b):
        return False
    for i in range(1, a.njoints):
        ia, ib = a.inertias[i], b.inertias[i]
        if not (
            ia.mass == ib.mass
            and np.array_equal(ia.lever, ib.lever)
            and np.array_equal(ia.inertia, ib.inertia)
            and np.array_equal(a.jointPlacements[i].homogeneous, b.jointPlacements[i].homogeneous)
        ):
            return False
    return bool(
        np.array_equal(a.armature, b.armature)
        and np.array_equal(a.gravity.vector, b.gravity.vector)
    )


def stack_models(models: Sequence[pin.Model]) -> pin.Model:
    """One ``pin.Model`` holding every model of ``models`` as its own tree under the universe.

    Joint j of arm i is named ``arm{i}/{name}``; its configuration and velocity occupy
    ``[i * nq, (i + 1) * nq)``. Inertias, joint placements, armature and gravity are copied
    bit for bit (fixed links were already lumped into their joint's inertia by the URDF parser).

    Raises:
        ModelError: the models differ in structure, or nq != nv (only such arms are stacked).

    """
    if len(models) == 0:
        raise ModelError("stack_models needs at least one model; got an empty sequence")
    ref = models[0]
    if ref.nq != ref.nv:
        raise ModelError(
            f"batch dynamics support arms with nq == nv (revolute/prismatic joints); got "
            f"nq={ref.nq}, nv={ref.nv}"
        )
    sig = _signature(ref)
    out = pin.Model()
    out.gravity = pin.Motion(ref.gravity.vector.copy())
    armature = []
    for i, m in enumerate(models):
        if _signature(m) != sig:
            raise ModelError(
                f"model {i} has a different structure from model 0 (joints, parents or sizes); "
                "every plant of a batch must be the same arm with different parameters"
            )
        if not np.array_equal(m.gravity.vector, ref.gravity.vector):
            raise ModelError(f"model {i} has a different gravity from model 0; use one gravity")
        ids = [0]
        for j in range(1, m.njoints):
            jid = out.addJoint(
                ids[m.parents[j]], m.joints[j], m.jointPlacements[j], f"arm{i}/{m.names[j]}"
            )
            # Assign, do not appendBodyToJoint: appending re-combines the inertia with a zero
            # one, (0 + m c) / m, which rounds and breaks bitwise equality with the plant.
            out.inertias[jid] = m.inertias[j]
            ids.append(jid)
        armature.append(np.asarray(m.armature, dtype=np.float64))
    out.armature = np.concatenate(armature)
    return out


class BatchDynamics:
    """ABA and RNEA for B plants, each with its own ``pin.Model`` parameters.

    Args:
        models: B models of the same arm (``Robot.model`` of each plant); one model repeated
            (or equal parameters everywhere) selects the shared path automatically.
        group_size: arms per stacked model (10 measured best: call overhead vs nv^3 workspace).
        threads: OpenMP threads (default: the cores available).
        method: "auto" (shared if all parameters are equal, else openmp when threads > 1,
            else serial), "openmp", "serial" or "shared".
        convention: ABA convention of the serial path: "world" (default: about 25 % faster
            here, and the convention of the parallel algorithms) or "local" (``pin.aba``'s
            default, bitwise equal to ``Robot._aba``). The two differ by rounding only.

    Inputs and outputs are (B, n) arrays (rows = plants), float64.

    """

    def __init__(
        self,
        models: Sequence[pin.Model],
        *,
        group_size: int = 20,
        threads: int | None = None,
        method: str = "auto",
        convention: str = "world",
    ) -> None:
        models = list(models)
        if convention not in ("world", "local"):
            raise ConfigurationError(f"convention must be 'world' or 'local'; got {convention!r}")
        self.convention = convention
        self._conv = pin.Convention.WORLD if convention == "world" else pin.Convention.LOCAL
        if len(models) == 0:
            raise ConfigurationError("BatchDynamics needs at least one model (B >= 1); got none")
        if method not in METHODS:
            raise ConfigurationError(f"method must be one of {METHODS}; got {method!r}")
        if int(group_size) < 1:
            raise ConfigurationError(f"group_size must be >= 1 arm per model; got {group_size!r}")
        self.threads = default_threads() if threads is None else int(threads)
        if self.threads < 1:
            raise ConfigurationError(f"threads must be >= 1; got {threads!r}")
        ref = models[0]
        if ref.nq != ref.nv:
            raise ModelError(
                f"batch dynamics support arms with nq == nv; got nq={ref.nq}, nv={ref.nv}"
            )
        sig = _signature(ref)
        seen: set[int] = set()  # a model repeated in the batch is checked once
        for i, m in enumerate(models):
            if id(m) in seen:
                continue
            seen.add(id(m))
            if _signature(m) != sig:
                raise ModelError(
                    f"plant {i} has a different structure from plant 0 (joints, parents or "
                    "sizes); every plant of a batch must be the same arm with its own parameters"
                )
        self.B = len(models)
        self.n = ref.nv
        unique = list({id(m): m for m in models}.values())
        shared = all(_same_parameters(ref, m) for m in unique)
        if method == "auto":
            method = "shared" if shared else ("openmp" if self.threads > 1 else "serial")
        if method == "shared" and not shared:
            raise ConfigurationError(
                "method='shared' needs every plant to have the same parameters; these differ. "
                "Use method='auto', 'openmp' or 'serial'"
            )
        self.method = method
        if method == "shared":
            self._model = ref.copy() if hasattr(ref, "copy") else pin.Model(ref)
            self._data = self._model.createData()
            self._pool = pin.ModelPool(self._model, self.threads)
            self.group_size = self.B
            self._Bp = self.B
        else:
            self._build_groups(models, int(group_size))
        self._alloc()
        if self.method == "openmp" and not self._check_parallel():
            warnings.warn(
                "pin.abaInParallel did not map column t to thread t here (fewer OpenMP threads "
                "than asked?); falling back to the serial loop over stacked models",
                RuntimeWarning,
                stacklevel=2,
            )
            self.method = "serial"

    # ---- construction --------------------------------------------------------------
    def _build_groups(self, models: list[pin.Model], group_size: int) -> None:
        T = self.threads if self.method == "openmp" else 1
        B = self.B
        # Smallest number of tuples of T groups, then the smallest k that fits B.
        per_tuple = T * max(1, min(group_size, -(-B // T)))
        n_tuples = -(-B // per_tuple)
        k = -(-B // (n_tuples * T))
        G = n_tuples * T
        self.group_size = k
        self._Bp = G * k
        padded = models + [models[-1]] * (self._Bp - B)
        # groups of the same models (a tuner's candidates x conditions repeat their plants)
        # share one stacked model and its workspace: built once, used one after the other
        built: dict[tuple[int, ...], tuple[pin.Model, pin.Data]] = {}
        self._groups, self._datas = [], []
        for g in range(G):
            members = padded[g * k : (g + 1) * k]
            key = tuple(id(m) for m in members)
            if key not in built:
                stacked = stack_models(members)
                built[key] = (stacked, stacked.createData())
            self._groups.append(built[key][0])
            self._datas.append(built[key][1])
        self._n_tuples = n_tuples
        if self.method == "openmp":
            self._pools = []
            for p in range(n_tuples):
                pool = pin.ModelPool(self._groups[p * T], T)
                entries = pool.getModels()
                for t in range(1, T):
                    entries[t] = self._groups[p * T + t]
                self._pools.append(pool)

    def _alloc(self) -> None:
        n, Bp = self.n, self._Bp
        self._in = [np.zeros((Bp, n)) for _ in range(3)]
        self._out = np.zeros((Bp, n))
        if self.method == "shared":
            self._cols = [x.T for x in self._in] + [self._out.T]
            return
        k = self.group_size
        flat = [x.reshape(-1) for x in (*self._in, self._out)]
        span = k * n
        G = len(self._groups)
        self._slices = [tuple(f[g * span : (g + 1) * span] for f in flat) for g in range(G)]
        if self.method == "openmp":
            T = self.threads
            rows = [x.reshape(G, span) for x in (*self._in, self._out)]
            self._tuples = [
                tuple(r[p * T : (p + 1) * T].T for r in rows) for p in range(self._n_tuples)
            ]

    def _check_parallel(self) -> bool:
        rng = np.random.default_rng(0)
        q = rng.uniform(-1, 1, (self._Bp, self.n))
        v = rng.uniform(-1, 1, (self._Bp, self.n))
        tau = rng.uniform(-1, 1, (self._Bp, self.n))
        got = self.run_unchecked("aba", q, v, tau).copy()
        ok = True
        for g, (model, data) in enumerate(zip(self._groups, self._datas, strict=True)):
            s = slice(g * self.group_size, (g + 1) * self.group_size)
            ref = pin.aba(
                model,
                data,
                q[s].reshape(-1),
                v[s].reshape(-1),
                tau[s].reshape(-1),
                pin.Convention.WORLD,
            )
            scale = 1.0 + np.abs(ref).max()
            ok &= bool(np.abs(got[s].reshape(-1) - ref).max() <= 1e-9 * scale)
        return ok

    # ---- evaluation ----------------------------------------------------------------
    def run_unchecked(
        self, which: str, x0: np.ndarray, x1: np.ndarray, x2: np.ndarray
    ) -> np.ndarray:
        """Unchecked: copy (B, n) inputs into the buffers, evaluate, return the output view."""
        B = x0.shape[0]  # self.B, or the padded count for the self-check
        q, v, w = self._in
        q[:B] = x0
        v[:B] = x1
        w[:B] = x2
        if self.method == "shared":
            fn = pin.abaInParallel if which == "aba" else pin.rneaInParallel
            c = self._cols
            fn(self.threads, self._pool, c[0], c[1], c[2], c[3])
        elif self.method == "openmp":
            fn = pin.abaInParallel if which == "aba" else pin.rneaInParallel
            T = self.threads
            for pool, cols in zip(self._pools, self._tuples, strict=True):
                fn(T, pool, cols[0], cols[1], cols[2], cols[3])
        elif which == "aba":
            conv = self._conv
            for model, data, s in zip(self._groups, self._datas, self._slices, strict=True):
                s[3][:] = pin.aba(model, data, s[0], s[1], s[2], conv)
        else:
            for model, data, s in zip(self._groups, self._datas, self._slices, strict=True):
                s[3][:] = pin.rnea(model, data, s[0], s[1], s[2])
        return self._out[:B]

    def _check(self, *arrays: tuple[str, Any]) -> list[np.ndarray]:
        out = []
        for name, x in arrays:
            arr = state_array(name, x, self.n)
            if arr.ndim != 2 or arr.shape[0] != self.B:
                raise ConfigurationError(
                    f"{name} must have shape ({self.B}, {self.n}) (one row per plant); got "
                    f"{arr.shape}"
                )
            out.append(arr)
        return out

    def aba(self, q: Any, v: Any, tau: Any) -> np.ndarray:
        """Accelerations (B, n) in rad/s^2 from torques ``tau`` (B, n) in N m (no friction)."""
        q, v, tau = self._check(("q", q), ("v", v), ("tau", tau))
        return self.run_unchecked("aba", q, v, tau).copy()

    def rnea(self, q: Any, v: Any, a: Any) -> np.ndarray:
        """Torques (B, n) in N m: M(q) a + C(q, v) v + G(q) per plant (no friction)."""
        q, v, a = self._check(("q", q), ("v", v), ("a", a))
        return self.run_unchecked("rnea", q, v, a).copy()

    def __repr__(self) -> str:
        return (
            f"BatchDynamics(B={self.B}, n={self.n}, method={self.method!r}, "
            f"group_size={self.group_size}, threads={self.threads})"
        )
