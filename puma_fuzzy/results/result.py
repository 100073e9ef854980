"""Simulation results: a read-only value object with npz save/load and table export.

Every array is sampled on the time grid ``t`` (T,) and has shape (T, n):
q, v, a (plant state and acceleration, rad, rad/s, rad/s^2), q_d, v_d, a_d (reference),
e = q_d - q (rad), tau (commanded torque after saturation, N m), tau_ext (external
disturbance torque, N m), Kp (1/s^2) and Kv (1/s) in force at each sample.
Row k is self-consistent: tau[k] and a[k] are evaluated at the state (q[k], v[k]).
"""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, MissingDependencyError

__all__ = ["SimulationResult"]

ARRAY_FIELDS = ("t", "q", "v", "a", "q_d", "v_d", "a_d", "e", "tau", "tau_ext", "Kp", "Kv")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Logged closed-loop run. Arrays are read-only; ``meta`` describes the run.

    ``meta`` keys written by :func:`~puma_fuzzy.simulate`: controller, integrator, control,
    dt, control_dt, t_final, joint_names, plant, and (when set) scenario.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    e: np.ndarray
    tau: np.ndarray
    tau_ext: np.ndarray
    Kp: np.ndarray
    Kv: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=np.float64)
        if t.ndim != 1:
            raise InputError(f"t must be 1-D (T,); got shape {t.shape}")
        object.__setattr__(self, "t", t)
        n = None
        for name in ARRAY_FIELDS[1:]:
            x = np.asarray(getattr(self, name), dtype=np.float64)
            if x.ndim != 2 or x.shape[0] != t.size or (n is not None and x.shape[1] != n):
                raise InputError(
                    f"{name} must have shape ({t.size}, {n if n is not None else 'n'}) "
                    f"to match t; got {x.shape}"
                )
            n = x.shape[1]
            object.__setattr__(self, name, x)
        for name in ARRAY_FIELDS:
            arr = getattr(self, name).view()
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "meta", dict(self.meta))

    # ---- views -------------------------------------------------------------------
    @property
    def edot(self) -> np.ndarray:
        """Velocity error e' = v_d - v (rad/s), (T, n)."""
        return self.v_d - self.v

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return int(self.q.shape[1])

    @property
    def n_samples(self) -> int:
        """Number of logged samples T (steps + 1 for a complete run)."""
        return int(self.t.size)

    @property
    def dt(self) -> float:
        """Integrator step (s), from ``meta`` or the grid."""
        if "dt" in self.meta:
            return float(self.meta["dt"])
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else float("nan")

    @property
    def joint_names(self) -> list[str]:
        """Joint names from ``meta`` (or joint1..n)."""
        names = self.meta.get("joint_names")
        if names and len(names) == self.n_joints:
            return list(names)
        return [f"joint{j + 1}" for j in range(self.n_joints)]

    def head(self, k: int) -> SimulationResult:
        """Return the first ``k`` samples (keeps a diverged run up to its last good step)."""
        return SimulationResult(
            **{name: getattr(self, name)[:k] for name in ARRAY_FIELDS}, meta=self.meta
        )

    # ---- save / load -------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write every array and ``meta`` (as JSON) to a compressed ``.npz``; return the path."""
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_suffix(p.suffix + ".npz") if p.suffix else p.with_suffix(".npz")
        p.parent.mkdir(parents=True, exist_ok=True)
        arrays = {name: getattr(self, name) for name in ARRAY_FIELDS}
        np.savez_compressed(
            p, meta=np.array(json.dumps(self.meta, default=_json_default)), **arrays
        )
        return p

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SimulationResult:
        """Read a result written by :meth:`save` (no pickle).

        Raises:
            InputError: the file is missing or is not a saved SimulationResult.

        """
        p = Path(path)
        if not p.is_file():
            raise InputError(
                f"no result file at {str(p)!r}; expected a .npz written by result.save()"
            )
        try:
            with np.load(p, allow_pickle=False) as data:
                missing = [k for k in (*ARRAY_FIELDS, "meta") if k not in data.files]
                if missing:
                    raise InputError(
                        f"{str(p)!r} is not a saved SimulationResult: missing {missing}"
                    )
                arrays = {k: np.array(data[k]) for k in ARRAY_FIELDS}
                meta = json.loads(str(data["meta"]))
        except (OSError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"cannot read {str(p)!r} as a SimulationResult npz: {exc}") from exc
        return cls(**arrays, meta=meta)

    # ---- tables ------------------------------------------------------------------
    def columns(self) -> dict[str, np.ndarray]:
        """Flat table: ``t`` and one column per array and joint, e.g. ``q_1``, ``tau_3``."""
        cols: dict[str, np.ndarray] = {"t": self.t}
        for name in ARRAY_FIELDS[1:]:
            arr = getattr(self, name)
            for j in range(self.n_joints):
                cols[f"{name}_{j + 1}"] = arr[:, j]
        return cols

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`columns` as CSV (header row, full float precision); return the path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        cols = self.columns()
        table = np.column_stack(list(cols.values()))
        with p.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(cols.keys())
            writer.writerows(table.tolist())
        return p

    def to_dataframe(self) -> Any:
        """Return :meth:`columns` as a pandas DataFrame indexed by ``t``.

        Raises:
            MissingDependencyError: pandas is not installed (``pip install pandas``).

        """
        try:
            import pandas as pd
        except ImportError as exc:
            raise MissingDependencyError(
                "to_dataframe() needs pandas, which is not installed; run `pip install pandas` "
                "or use result.to_csv(path) / result.columns()"
            ) from exc
        cols = self.columns()
        return pd.DataFrame(cols).set_index("t")


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return repr(obj)
