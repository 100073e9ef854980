"""Worker processes for big batches: rows split between forked processes, shared-memory logs.

Each worker runs :func:`~puma_fuzzy.sim.core.run_loop` on its rows (``loop.rows(lo, hi)``:
plants, the controller's per-row parameters, noise streams and states sliced together) and
writes its columns of the log arrays, which live in anonymous shared memory. Workers die with
their parent: the kernel sends them SIGKILL when the parent dies (``PR_SET_PDEATHSIG``,
Linux), and a worker whose parent changed exits at its next chunk. Ctrl-C in the
parent sets the shared stop flag; each worker posts the chunk boundary it reached, the
parent picks the largest, and every worker runs to that step and reports: the rows of all
workers end at the same step.
Inside a daemonic process (a pool worker, a dask worker) nothing forks: :func:`can_fork`.
"""

from __future__ import annotations

import ctypes
import mmap
import os
import signal
import sys
import time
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
) -> tuple[list[dict[str, Any] | None], bool]:
    """Run the row slices ``bounds[w]:bounds[w+1]`` in forked workers; return their outcomes.

    Returns (outcomes in row order, interrupted). A worker's exception is re-raised here. A
    worker that died without a word (SIGKILL, the out-of-memory killer) stops the others at
    an agreed step and leaves None as its outcome: the caller keeps the others' rows.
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
        stop[1] = 0  # at once: no agreement on a common step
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
                        outcomes[w] = ("died", _died(w, procs[w].exitcode))
                        stop[0] = 1  # the others stop at an agreed step and report
                    pending.discard(w)
                elif not procs[w].is_alive() and not conns[w].poll(0):
                    outcomes[w] = ("died", _died(w, procs[w].exitcode))
                    stop[0] = 1
                    pending.discard(w)
            _agree_on_stop(stop, pending, outcomes)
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
    if all(o[0] == "died" for o in outcomes):
        raise outcomes[0][1]  # nothing finished: nothing to keep
    results = [o[1] if o[0] == "ok" else None for o in outcomes]
    return results, interrupted or any(r["interrupted"] for r in results if r is not None)


def _agree_on_stop(stop: np.ndarray, pending: set[int], outcomes: list[Any]) -> None:
    """Set the step every worker ends at, once each running one has posted where it stopped.

    The step is the largest chunk boundary posted, or the last step of a worker that
    finished. ``stop`` = [flag, agreed step (-1: not yet), step reached by worker w at 2 + w (-1)].
    """
    if not stop[0] or stop[1] >= 0 or any(stop[2 + w] < 0 for w in pending):
        return
    reached = [int(stop[2 + w]) for w in range(len(outcomes)) if stop[2 + w] >= 0]
    for o in outcomes:
        if o is not None and o[0] == "ok":
            reached.append(int(o[1]["written"]) - 1)
    stop[1] = max(reached) if reached else 0


class _WorkerStop:
    """A worker's view of the shared stop array: ``stop[0]`` the flag, ``agree(k)`` the step.

    At its first chunk boundary after the flag, a worker posts that step, waits until the
    parent has agreed on the step every worker ends at (:func:`_agree_on_stop`), and runs on
    to it: the rows of every worker then stop at the same step, so the partial result's
    metrics cover exactly its logs.
    """

    def __init__(self, shared: np.ndarray, w: int, parent: int):
        self.shared, self.w, self.parent = shared, w, parent

    def __getitem__(self, i: int) -> Any:
        return self.shared[i]

    def __setitem__(self, i: int, value: Any) -> None:
        self.shared[i] = value

    def agree(self, k: int) -> bool:
        sh = self.shared
        if sh[2 + self.w] < 0:
            sh[2 + self.w] = k
        while sh[1] < 0:
            time.sleep(0.001)
            if os.getppid() != self.parent:  # orphaned: nobody will agree
                os._exit(1)
        return k >= int(sh[1])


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
        flag = _WorkerStop(stop, w, parent) if stop.shape[0] > 2 + w else stop
        out = run_loop(loop.rows(lo, hi), views, tick, flag, catch_interrupt=False)
        conn.send(("ok", out))
    except BaseException as exc:  # report every failure to the parent
        try:
            conn.send(("error", exc))
        except Exception:
            conn.send(("error", RuntimeError(f"batch worker {w} failed: {exc!r}")))
    finally:
        conn.close()
