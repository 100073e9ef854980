"""Worker processes for big batches: rows split between forked processes, shared-memory logs.

Each worker runs :func:`~puma_fuzzy.sim.core.run_loop` on its rows (``loop.rows(lo, hi)``:
plants, the controller's per-row parameters, noise streams and states sliced together) and
writes its columns of the log arrays, which live in anonymous shared memory. Workers die with
their parent: the kernel sends them SIGKILL when the parent dies (``PR_SET_PDEATHSIG``,
Linux), and a worker whose parent changed exits at its next chunk. Ctrl-C in the
parent sets the shared stop flag; workers finish their chunk and report what they computed.
Inside a daemonic process (a pool worker, a dask worker) nothing forks: :func:`can_fork`.
"""

from __future__ import annotations

import ctypes
import mmap
import os
import signal
import sys
from typing import Any

import numpy as np

from ..control.scheduler import serial_kernels_only
from .core import Loop, run_loop

__all__ = ["can_fork", "run_forked", "shared_empty"]

_PR_SET_PDEATHSIG = 1


def can_fork() -> bool:
    """Tell whether this process may fork batch workers (POSIX, not a daemonic process)."""
    import multiprocessing as mp

    return hasattr(os, "fork") and not mp.current_process().daemon


def shared_empty(shape: tuple[int, ...], dtype: Any, shared: bool) -> np.ndarray:
    """np.empty, or the same in anonymous shared memory (visible to forked workers)."""
    dtype = np.dtype(dtype)
    if not shared:
        return np.empty(shape, dtype)
    count = int(np.prod(shape))
    buf = mmap.mmap(-1, max(1, count * dtype.itemsize))  # MAP_SHARED | MAP_ANONYMOUS
    return np.frombuffer(buf, dtype=dtype, count=count).reshape(shape)


def _die_with_parent() -> None:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux; no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - no prctl: the getppid check remains
        pass


def run_forked(
    loop: Loop,
    bounds: np.ndarray,
    logs: dict[str, np.ndarray],
    progress: np.ndarray,
    stop: np.ndarray,
    bar: Any,
) -> tuple[list[dict[str, Any]], bool]:
    """Run the row slices ``bounds[w]:bounds[w+1]`` in forked workers; return their outcomes.

    Returns (outcomes in row order, interrupted). A worker's exception is re-raised here.
    """
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    procs, conns = [], []
    parent = os.getpid()
    try:
        for w in range(len(bounds) - 1):
            parent_conn, child_conn = ctx.Pipe(duplex=False)
            p = ctx.Process(
                target=_worker,
                args=(loop, int(bounds[w]), int(bounds[w + 1]), logs, progress, w, stop),
                kwargs={"conn": child_conn, "parent": parent},
                daemon=True,
            )
            p.start()
            child_conn.close()
            procs.append(p)
            conns.append(parent_conn)
    except BaseException:  # Ctrl-C while starting: stop the started workers, then re-raise
        stop[0] = 1
        for p in procs:
            p.join(5.0)
            if p.is_alive():
                p.terminate()
        raise
    outcomes: list[Any] = [None] * len(procs)
    interrupted = False
    pending = set(range(len(procs)))
    while pending:
        try:
            for w in list(pending):
                if conns[w].poll(0.05):
                    try:
                        outcomes[w] = conns[w].recv()
                    except EOFError:
                        procs[w].join(1.0)
                        outcomes[w] = ("error", _died(w, procs[w].exitcode))
                    pending.discard(w)
                elif not procs[w].is_alive() and not conns[w].poll(0):
                    outcomes[w] = ("error", _died(w, procs[w].exitcode))
                    pending.discard(w)
            if bar is not None:
                bar.update(max(0, int(progress.min()) - bar.n))
        except KeyboardInterrupt:
            interrupted = True
            stop[0] = 1  # workers stop at their next chunk boundary and report
    for p in procs:
        p.join()
    for o in outcomes:
        if o[0] == "error":
            raise o[1]
    results = [o[1] for o in outcomes]
    return results, interrupted or any(r["interrupted"] for r in results)


def _died(w: int, code: Any) -> RuntimeError:
    return RuntimeError(
        f"batch worker {w} died (exit code {code}) without a result; run with workers=1 to "
        "see the error"
    )


def _worker(
    loop: Loop,
    lo: int,
    hi: int,
    logs: dict[str, np.ndarray],
    progress: np.ndarray,
    w: int,
    stop: np.ndarray,
    *,
    conn: Any,
    parent: int,
) -> None:
    _die_with_parent()
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and sets `stop`
    serial_kernels_only()

    def tick(k: int) -> None:
        progress[w] = k
        if os.getppid() != parent:  # orphaned (no prctl): stop computing
            os._exit(1)

    try:
        views = {name: arr[:, lo:hi] for name, arr in logs.items()}
        out = run_loop(loop.rows(lo, hi), views, tick, stop, catch_interrupt=False)
        conn.send(("ok", out))
    except BaseException as exc:  # report every failure to the parent
        try:
            conn.send(("error", exc))
        except Exception:
            conn.send(("error", RuntimeError(f"batch worker {w} failed: {exc!r}")))
    finally:
        conn.close()
