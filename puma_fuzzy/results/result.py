"""Simulation results: a read-only value object with npz save/load and table export.

Every array is sampled on the time grid ``t`` (T,) and has shape (T, n):
q, v, a (plant state and acceleration, rad, rad/s, rad/s^2), q_d, v_d, a_d (reference),
e = q_d - q (rad), tau (commanded torque after saturation, N m), tau_ext (external
disturbance torque, N m), Kp (1/s^2) and Kv (1/s) in force at each sample.
Row k is self-consistent: tau[k] and a[k] are evaluated at the state (q[k], v[k]).
"""

from __future__ import annotations

import csv
import io
import json
import os
import struct
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._files import atomic_write
from .._json import dumps as strict_json
from ..errors import InputError, MissingDependencyError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["FORMAT_VERSION", "SimulationResult"]

ARRAY_FIELDS = ("t", "q", "v", "a", "q_d", "v_d", "a_d", "e", "tau", "tau_ext", "Kp", "Kv")

FORMAT_VERSION = 1
"""Layout version of :meth:`SimulationResult.save` files (member ``format_version``)."""

# What a truncated or corrupted file can make zipfile, zlib and numpy raise.
_READ_ERRORS = (
    OSError,
    EOFError,
    ValueError,
    TypeError,
    KeyError,
    IndexError,
    OverflowError,
    NotImplementedError,
    RuntimeError,
    MemoryError,
    zipfile.BadZipFile,
    zlib.error,
    struct.error,
)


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

    def __repr__(self) -> str:
        m = self.meta
        what = ", ".join(
            f"{k}={m[k]!r}" for k in ("controller", "scenario", "integrator") if m.get(k)
        )
        span = f"t = {self.t[0]:.4g}..{self.t[-1]:.4g} s" if self.t.size else "no samples"
        err = (
            f", max |e| = {np.rad2deg(np.abs(self.e).max()):.3g} deg"
            if self.e.size and np.isfinite(self.e).all()
            else ""
        )
        return (
            f"SimulationResult({what + ', ' if what else ''}{self.n_samples} samples, {span}, "
            f"{self.n_joints} joints{err})"
        )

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

    # ---- figures (matplotlib imported here, on demand: the result stays a value) ----
    def plot(self, **options: Any) -> Figure:
        """Draw the paper's Figure 3 of this run: q_d and q (top), the error and band (bottom).

        One column per joint, degrees by default; returns the matplotlib ``Figure`` (it shows
        inline in a notebook). ``options`` are those of
        :func:`~puma_fuzzy.viz.plotting.plot_figure3` (``joints``, ``units``, ``t_max``,
        ``title``, ``band``). To overlay several runs, pass them to that function.
        """
        from ..viz.plotting import plot_figure3

        return plot_figure3(self, **options)

    def plot_gains(self, **options: Any) -> Figure:
        """Draw Kp(t) (1/s^2) and Kv(t) (1/s) per joint; returns the Figure.

        See :func:`~puma_fuzzy.viz.plotting.plot_gains`.
        """
        from ..viz.plotting import plot_gains

        return plot_gains(self, **options)

    def plot_torques(self, **options: Any) -> Figure:
        """Draw tau(t) per joint (N m); returns the Figure.

        See :func:`~puma_fuzzy.viz.plotting.plot_torques` (``tau_max``: effort-limit lines).
        """
        from ..viz.plotting import plot_torques

        return plot_torques(self, **options)

    # ---- save / load -------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write every array and ``meta`` (as JSON) to a compressed ``.npz``; return the path.

        The write is atomic: a failed write (full disk, Ctrl-C) leaves an earlier file at
        ``path`` unchanged. The file records :data:`FORMAT_VERSION`.

        Raises:
            InputError: the path is a directory, lies under a regular file, or is not
                writable.

        """
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_suffix(p.suffix + ".npz") if p.suffix else p.with_suffix(".npz")
        arrays = {name: getattr(self, name) for name in ARRAY_FIELDS}
        meta = np.array(strict_json(self.meta, default=_json_default))
        version = np.array(FORMAT_VERSION, dtype=np.int64)
        return atomic_write(
            p,
            lambda fh: np.savez_compressed(fh, meta=meta, format_version=version, **arrays),
            what="result file",
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SimulationResult:
        """Read a result written by :meth:`save` (no pickle).

        Every member is read through the zip CRC check, and each array's header is checked
        against its data size before anything is allocated.

        Raises:
            InputError: the file is missing, truncated, corrupted, not a saved
                SimulationResult, or written in another format version; the message
                names the file.

        """
        p = Path(path)
        if p.is_dir():
            raise InputError(
                f"result file {str(p)!r} is a directory; give a .npz written by result.save()"
            )
        if not p.is_file():
            raise InputError(
                f"no result file at {str(p)!r}; expected a .npz written by result.save()"
            )
        name = str(p)
        try:
            with zipfile.ZipFile(p) as zf:
                members = {m.removesuffix(".npy"): m for m in zf.namelist()}
                version = (
                    int(_read_npy(zf, members["format_version"], name, "i"))
                    if "format_version" in members
                    else 1  # files written before the field existed have the same layout
                )
                if version != FORMAT_VERSION:
                    raise InputError(
                        f"{name!r} was saved in SimulationResult format version {version}; "
                        f"this puma_fuzzy reads version {FORMAT_VERSION}: load it with the "
                        f"puma_fuzzy that wrote it, or re-run the simulation"
                    )
                missing = [k for k in (*ARRAY_FIELDS, "meta") if k not in members]
                if missing:
                    raise InputError(f"{name!r} is not a saved SimulationResult: missing {missing}")
                arrays = {k: _read_npy(zf, members[k], name, "f") for k in ARRAY_FIELDS}
                meta_text = _read_npy(zf, members["meta"], name, "U")
        except _READ_ERRORS as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(
                f"cannot read {name!r} as a SimulationResult npz (truncated or corrupted?): "
                f"{type(exc).__name__}: {exc}; re-save it with result.save()"
            ) from exc
        try:
            meta = json.loads(str(meta_text))
        except ValueError as exc:
            raise InputError(
                f"{name!r}: its meta is not valid JSON ({exc}); file corrupted?"
            ) from exc
        if not isinstance(meta, dict):
            raise InputError(f"{name!r}: its meta must be a JSON object; got {type(meta).__name__}")
        try:
            return cls(**arrays, meta=meta)
        except InputError as exc:
            raise InputError(f"{name!r} holds inconsistent arrays: {exc}") from exc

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
        """Write :meth:`columns` as CSV (header row, full float precision); return the path.

        The write is atomic (an earlier file survives a failed write).
        """
        cols = self.columns()
        table = np.column_stack(list(cols.values()))

        def write(fh: Any) -> None:
            writer = csv.writer(fh)
            writer.writerow(cols.keys())
            writer.writerows(table.tolist())

        return atomic_write(path, write, text=True, newline="", what="CSV file")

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


def _read_npy(zf: zipfile.ZipFile, member: str, name: str, kind: str) -> np.ndarray:
    """Read one ``.npy`` member (CRC-checked), its dtype kind and size checked first.

    ``kind`` is "f" (a float64 array), "i" (an integer scalar) or "U" (a string scalar).
    """
    raw = zf.read(member)  # zipfile checks the CRC-32 when it reaches the end
    fp = io.BytesIO(raw)
    major, _ = np.lib.format.read_magic(fp)
    if major == 1:
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
    elif major in (2, 3):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
    else:
        raise InputError(f"{name!r}: member {member!r} has unknown .npy version {major}")
    what = {"f": "a float64 array", "i": "an integer scalar", "U": "a string scalar"}[kind]
    ok_kind = dtype.kind == kind and (kind != "f" or dtype.itemsize == 8)
    if not ok_kind or dtype.hasobject or (kind != "f" and shape != ()):
        raise InputError(
            f"{name!r}: member {member!r} must be {what}; got dtype {dtype.str}, shape {shape}"
        )
    count = 1
    for d in shape:
        count *= int(d)
    if count * dtype.itemsize != len(raw) - fp.tell():
        raise InputError(
            f"{name!r}: member {member!r} declares shape {shape} ({count * dtype.itemsize} "
            f"bytes) but holds {len(raw) - fp.tell()} bytes; the file is corrupted"
        )
    fp.seek(0)
    return np.asarray(np.lib.format.read_array(fp, allow_pickle=False))


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return repr(obj)
