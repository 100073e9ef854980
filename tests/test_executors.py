"""run_tasks and chunk_bounds: order, interruption, errors, on several kinds of executor."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from puma_fuzzy.errors import ConfigurationError
from puma_fuzzy.studies.executors import TasksInterrupted, chunk_bounds, run_tasks


def _square_after(x: int, delay: float) -> int:
    time.sleep(delay)
    return x * x


@pytest.mark.parametrize(("n", "size"), [(0, 3), (1, 1), (7, 3), (9, 3), (20, 7), (5, 100)])
def test_chunk_bounds_cover_in_order(n, size):
    bounds = chunk_bounds(n, size)
    covered = [i for lo, hi in bounds for i in range(lo, hi)]
    assert covered == list(range(n))
    assert all(hi - lo == size for lo, hi in bounds[:-1])
    assert all(0 < hi - lo <= size for lo, hi in bounds)
    expected_count = -(-n // size)  # ceiling division
    assert len(bounds) == expected_count


def test_chunk_bounds_none_is_one_chunk():
    assert chunk_bounds(12, None) == [(0, 12)]
    assert chunk_bounds(0, None) == []


@pytest.mark.parametrize(
    ("n", "size", "match"),
    [
        (5, 0, "chunk_size must be >= 1; got 0"),
        (5, 2.5, "chunk_size must be an integer >= 1; got 2.5"),
        (5, True, "chunk_size must be an integer"),
        (-1, 3, "n_items must be >= 0; got -1"),
        ("5", 3, "n_items must be an integer"),
    ],
)
def test_chunk_bounds_bad_sizes(n, size, match):
    with pytest.raises(ConfigurationError, match=match):
        chunk_bounds(n, size)


def test_in_process_runs_in_order():
    calls = []

    def record(x):
        calls.append(x)
        return -x

    assert run_tasks(record, [(i,) for i in range(5)]) == [0, -1, -2, -3, -4]
    assert calls == [0, 1, 2, 3, 4]


def test_order_kept_when_tasks_complete_in_reverse():
    n = 6
    finished = []
    lock = threading.Lock()

    def task(x):
        time.sleep(0.05 * (n - x))  # the last task finishes first
        with lock:
            finished.append(x)
        return x * x

    with ThreadPoolExecutor(max_workers=n) as pool:
        out = run_tasks(task, [(i,) for i in range(n)], executor=pool, progress=False)
    assert finished == list(reversed(range(n)))  # they really completed out of order
    assert out == [i * i for i in range(n)]


class _PollFuture:
    """A future of no known kind (only done/result/cancel): run_tasks polls it."""

    def __init__(self, value, ready_after):
        self._value = value
        self._ready_at = time.monotonic() + ready_after
        self.cancelled = False

    def done(self):
        return time.monotonic() >= self._ready_at

    def result(self):
        if isinstance(self._value, BaseException):
            raise self._value
        return self._value

    def cancel(self):
        self.cancelled = True
        return True


class _PollExecutor:
    """Runs fn at submit; the future reports done after a delay (reverse order here)."""

    def __init__(self, n):
        self.n = n
        self.futures = []

    def submit(self, fn, *args):
        try:
            value = fn(*args)
        except BaseException as exc:  # noqa: BLE001 - handed back through .result()
            value = exc
        fut = _PollFuture(value, 0.02 * (self.n - len(self.futures)))
        self.futures.append(fut)
        return fut


def test_generic_futures_polled_and_ordered():
    ex = _PollExecutor(4)
    assert run_tasks(lambda x: x + 10, [(i,) for i in range(4)], executor=ex) == [10, 11, 12, 13]


def test_interrupt_cancels_pending_and_keeps_done():
    class _Interrupt(KeyboardInterrupt):
        pass

    ex = _PollExecutor(4)

    def task(i):
        if i == 1:
            raise _Interrupt  # the user pressed Ctrl-C while .result() waited on task 1
        return i * 100

    # completion order (reverse): 3, 2, 1 -> the interrupt comes after 3 and 2 are done
    with pytest.raises(TasksInterrupted, match="after 2 of 4 tasks") as info:
        run_tasks(task, [(i,) for i in range(4)], executor=ex, progress=False)
    assert info.value.done == {3: 300, 2: 200}
    assert info.value.n_tasks == 4
    assert isinstance(info.value, KeyboardInterrupt)
    assert isinstance(info.value.__cause__, _Interrupt)
    assert ex.futures[0].cancelled  # task 0 had not finished: cancelled
    assert not ex.futures[3].cancelled


def test_interrupt_from_as_completed_with_thread_pool(monkeypatch):
    import puma_fuzzy.studies.executors as executors

    real = executors.concurrent.futures.as_completed

    def interrupted_after_first(futures):
        it = real(futures)
        yield next(it)
        raise KeyboardInterrupt

    monkeypatch.setattr(executors.concurrent.futures, "as_completed", interrupted_after_first)
    gate = threading.Event()

    def task(i):
        if i > 0:
            gate.wait(5.0)
        return i

    with ThreadPoolExecutor(max_workers=1) as pool:
        with pytest.raises(TasksInterrupted) as info:
            run_tasks(task, [(i,) for i in range(4)], executor=pool, progress=False)
        gate.set()
    assert info.value.done == {0: 0}
    assert info.value.n_tasks == 4


def test_interrupt_in_process_keeps_done():
    def task(i):
        if i == 2:
            raise KeyboardInterrupt
        return i

    with pytest.raises(TasksInterrupted) as info:
        run_tasks(task, [(i,) for i in range(5)])
    assert info.value.done == {0: 0, 1: 1}
    assert info.value.n_tasks == 5


def test_task_error_propagates_with_its_index():
    def task(i):
        if i == 2:
            raise ValueError(f"bad value {i}")
        return i

    with ThreadPoolExecutor(max_workers=2) as pool:
        with pytest.raises(ValueError, match="bad value 2") as info:
            run_tasks(task, [(i,) for i in range(4)], executor=pool, progress=False)
    notes = getattr(info.value, "__notes__", None)
    if notes is not None:  # Python 3.11+
        assert any("task 2 of 4" in note for note in notes)
    with pytest.raises(ValueError, match="bad value 2"):
        run_tasks(task, [(i,) for i in range(4)])


def test_executor_without_submit_is_refused():
    with pytest.raises(ConfigurationError, match=r"submit\(fn, \*args\).*got builtins.str"):
        run_tasks(abs, [(1,)], executor="dask")


def test_task_not_a_tuple_is_refused():
    with pytest.raises(ConfigurationError, match=r"task 1 must be a tuple.*\(x,\)"):
        run_tasks(abs, [(1,), 2])


def test_progress_bar_counts_completed_tasks(monkeypatch):
    import puma_fuzzy.studies.executors as executors

    bars = []

    class _Bar:
        def __init__(self, **kwargs):
            self.kwargs = kwargs
            self.n = 0
            self.closed = False
            bars.append(self)

        def update(self, k):
            self.n += k

        def close(self):
            self.closed = True

    monkeypatch.setattr(executors, "progress_bar", lambda show, **kw: _Bar(**kw) if show else None)
    with ThreadPoolExecutor(max_workers=2) as pool:
        run_tasks(_square_after, [(i, 0.0) for i in range(5)], executor=pool, progress=True)
    assert len(bars) == 1
    assert bars[0].n == 5 and bars[0].kwargs["total"] == 5 and bars[0].closed
    run_tasks(_square_after, [(1, 0.0)], progress=None)  # one task: no bar in auto mode
    assert len(bars) == 1
