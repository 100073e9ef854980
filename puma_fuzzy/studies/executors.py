"""Run independent tasks in this process or on a user's executor, results in task order.

A study splits its work into tasks (argument tuples of one picklable function) and hands
them to :func:`run_tasks`. Without an executor the tasks run here, one after another.
With one, anything that has ``submit(fn, *args)`` returning futures with ``.result()``
works: :class:`concurrent.futures.ProcessPoolExecutor`, loky, a ``dask.distributed``
``Client`` or ``client.get_executor()``. The user owns the executor; this module only
submits, waits and collects. dask is imported only when the futures are dask's.
"""

from __future__ import annotations

import concurrent.futures
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from .._progress import progress_bar
from .._validation import whole_number
from ..errors import ConfigurationError, WorkersLost

__all__ = ["TasksInterrupted", "WorkersLost", "chunk_bounds", "run_tasks"]

_AUTO_PROGRESS_TASKS = 2
"""``progress=None`` draws a bar (in an interactive session) from this many tasks on."""

_POLL_SECONDS = 0.01  # s between .done() polls of futures of an unknown kind


class TasksInterrupted(KeyboardInterrupt):
    """Ctrl-C while :func:`run_tasks` waited; the finished results are kept.

    Attributes:
        done: results of the finished tasks by task index.
        n_tasks: number of tasks submitted.

    """

    def __init__(self, done: dict[int, Any], n_tasks: int):
        super().__init__(
            f"interrupted after {len(done)} of {n_tasks} tasks; their results are in .done "
            f"(by task index), the pending tasks were cancelled"
        )
        self.done = done
        self.n_tasks = n_tasks


def _worker_lost(exc: BaseException) -> bool:
    """Tell whether ``exc`` says the worker running a task died (not that the task failed)."""
    from concurrent.futures.process import BrokenProcessPool

    if isinstance(exc, BrokenProcessPool):
        return True
    kind = type(exc)
    module = kind.__module__.split(".")[0]
    if module in ("loky", "joblib") and kind.__name__ == "TerminatedWorkerError":
        return True
    # dask: KilledWorker (the task's workers died allowed-failures times), a lost future
    return module in ("distributed", "dask") and kind.__name__ in (
        "KilledWorker",
        "FutureCancelledError",
        "CancelledError",
    )


def chunk_bounds(n_items: int, chunk_size: int | None) -> list[tuple[int, int]]:
    """Split ``range(n_items)`` into contiguous ``[lo, hi)`` ranges, in order.

    Every range holds ``chunk_size`` items but the last, which holds the rest.

    Args:
        n_items: number of items, an integer >= 0 (0 gives no range).
        chunk_size: items per range, an integer >= 1; None puts all items in one range.

    Raises:
        ConfigurationError: ``n_items`` or ``chunk_size`` is not a whole number in range.

    """
    n_items = whole_number("n_items", n_items, 0, "give the number of items, 0 or more")
    if chunk_size is None:
        return [(0, n_items)] if n_items else []
    chunk_size = whole_number(
        "chunk_size", chunk_size, 1, "give a whole number of items per task >= 1, or None"
    )
    return [(lo, min(lo + chunk_size, n_items)) for lo in range(0, n_items, chunk_size)]


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    *,
    executor: Any = None,
    progress: bool | None = None,
    desc: str = "tasks",
) -> list[Any]:
    """Return ``[fn(*args) for args in tasks]``, run here or on ``executor``.

    With an executor every task is submitted at once and the results are collected as
    they complete, then returned in task order: the result does not depend on the
    executor, the number of workers or the completion order as long as ``fn`` is pure.

    Args:
        fn: the task function; picklable (module level) when the executor runs in other
            processes.
        tasks: argument tuples, one per task.
        executor: None (run in this process, in order) or an object with
            ``submit(fn, *args)`` returning futures with ``.result()``.
        progress: tqdm bar over completed tasks; None draws one in an interactive session
            when there are several tasks.
        desc: label of the bar.

    Raises:
        ConfigurationError: ``executor`` has no ``submit`` method, or a task is not a tuple.
        TasksInterrupted: Ctrl-C while waiting; the pending futures are cancelled and the
            finished results are in ``.done``.
        WorkersLost: workers died (a killed process, a dask ``KilledWorker``) and tasks
            were lost after one resubmission each; the finished results are in ``.done``.
        Exception: the first failing task's own exception, with a note naming the task
            index (Python 3.11+); the pending futures are cancelled.

    """
    tasks = list(tasks)
    for i, args in enumerate(tasks):
        if not isinstance(args, tuple):
            raise ConfigurationError(
                f"task {i} must be a tuple of arguments for fn; got {type(args).__name__}: "
                f"wrap a single argument as (x,)"
            )
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ConfigurationError(
            f"executor must have a submit(fn, *args) method returning futures (e.g. "
            f"concurrent.futures.ProcessPoolExecutor(), a dask.distributed Client); got "
            f"{type(executor).__module__}.{type(executor).__qualname__}: pass one of those, "
            f"or None to run in this process"
        )
    n = len(tasks)
    show = progress
    if show is None and n < _AUTO_PROGRESS_TASKS:
        show = False
    bar = progress_bar(show, total=n, desc=desc, unit="task") if n else None
    done: dict[int, Any] = {}
    try:
        if executor is None:
            _run_here(fn, tasks, done, bar, desc)
        else:
            _run_on(executor, fn, tasks, done, bar, desc)
    finally:
        if bar is not None:
            bar.close()
    return [done[i] for i in range(n)]


def _run_here(
    fn: Callable[..., Any], tasks: list[tuple[Any, ...]], done: dict[int, Any], bar: Any, desc: str
) -> None:
    """Run the tasks in this process, in order, filling ``done``."""
    for i, args in enumerate(tasks):
        try:
            done[i] = fn(*args)
        except KeyboardInterrupt as exc:
            raise TasksInterrupted(done, len(tasks)) from exc
        except Exception as exc:
            _note(exc, i, len(tasks), desc)
            raise
        if bar is not None:
            bar.update(1)


def _run_on(
    executor: Any,
    fn: Callable[..., Any],
    tasks: list[tuple[Any, ...]],
    done: dict[int, Any],
    bar: Any,
    desc: str,
) -> None:
    """Submit every task to ``executor`` and collect the results as they complete.

    A task whose worker died is resubmitted once; if that is refused or dies too, the run
    goes on with the others and ends with :class:`WorkersLost` carrying the finished ones.
    """
    futures: list[Any] = []
    retried: set[int] = set()
    lost: list[int] = []
    cause = ""
    try:
        for args in tasks:
            futures.append(executor.submit(fn, *args))
        wave = list(enumerate(futures))
        while wave:
            index = {id(f): i for i, f in wave}
            again: list[tuple[int, Any]] = []
            for fut in _as_completed([f for _, f in wave]):
                i = index[id(fut)]
                try:
                    done[i] = fut.result()
                except KeyboardInterrupt:
                    raise
                except Exception as exc:
                    if not _worker_lost(exc):
                        _cancel(futures)
                        _note(exc, i, len(tasks), desc)
                        raise
                    cause = cause or f"{type(exc).__name__}: {exc}"
                    retry = _resubmit(executor, fut, fn, tasks[i]) if i not in retried else None
                    retried.add(i)
                    if retry is None:
                        lost.append(i)
                    else:
                        futures.append(retry)
                        again.append((i, retry))
                    continue
                if bar is not None:
                    bar.update(1)
            wave = again
    except KeyboardInterrupt as exc:
        _cancel(futures)
        raise TasksInterrupted(done, len(tasks)) from exc
    if lost:
        raise WorkersLost(done, len(tasks), sorted(lost), cause)


def _resubmit(executor: Any, fut: Any, fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    """Submit a lost task again; None when the executor refuses (a broken process pool).

    A dask future is retried in place (``Future.retry``): submitting the same pure task again
    would only return the erred one under the same key.
    """
    try:
        if type(fut).__module__.split(".")[0] == "distributed" and hasattr(fut, "retry"):
            fut.retry()
            return fut
        return executor.submit(fn, *args)
    except Exception:  # noqa: BLE001 - BrokenProcessPool, RuntimeError after shutdown, ...
        return None


def _as_completed(futures: list[Any]) -> Iterator[Any]:
    """Yield ``futures`` as they complete, with the waiting primitive of their kind."""
    if not futures:
        return
    if all(isinstance(f, concurrent.futures.Future) for f in futures):
        yield from concurrent.futures.as_completed(futures)
        return
    if type(futures[0]).__module__.split(".")[0] == "distributed":
        from distributed import as_completed as dask_as_completed

        yield from dask_as_completed(futures)
        return
    pending = list(futures)
    while pending:
        still = []
        for f in pending:
            if f.done():
                yield f
            else:
                still.append(f)
        pending = still
        if pending:
            time.sleep(_POLL_SECONDS)


def _cancel(futures: list[Any]) -> None:
    """Cancel every future that has not finished (best effort: running ones may go on)."""
    for f in futures:
        try:
            if not f.done():
                f.cancel()
        except Exception:  # noqa: BLE001 - cancelling is best effort while raising
            pass


def _note(exc: BaseException, i: int, n: int, desc: str) -> None:
    """Add a note naming the failing task to ``exc`` (Python 3.11+; nothing on 3.10)."""
    add_note = getattr(exc, "add_note", None)
    if add_note is not None:
        add_note(f"raised by task {i} of {n} ({desc})")
