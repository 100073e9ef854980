"""Ctrl-C at every point of the chunk flush: a partial result counts each step once.

The flush of ``sim/core.run_loop`` computes a chunk's metrics aside, copies its log rows,
then commits the metrics and its "done" mark in one step. A KeyboardInterrupt injected
before, inside and after each of those stages must leave a partial result whose metrics
equal :func:`~puma_fuzzy.compute_metrics` recomputed from its own logs.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.results.batch_result import METRIC_NAMES
from puma_fuzzy.results.metrics import MetricsAccumulator
from puma_fuzzy.sim import core

CHUNK_MAX = 1000  # steps per chunk in this module (conftest): the runs cross chunk boundaries
T_FINAL, DT = 3.0, 1e-3  # 3 chunks of 1000 steps (chunk_steps(B) for small B)
STAGES = (
    "prepare_start",
    "prepare_end",
    "logs_middle",
    "logs_end",
    "commit_start",
    "commit_end",
)


def _inject(monkeypatch: pytest.MonkeyPatch, stage: str, at_call: int) -> dict[str, int]:
    """Raise KeyboardInterrupt once, at ``stage`` of the ``at_call``-th flush."""
    state = {"prepare": 0, "logs": 0, "commit": 0, "fired": 0}

    def fire(kind: str, where: str) -> None:
        if not state["fired"] and state[kind] == at_call and stage == where:
            state["fired"] = 1
            raise KeyboardInterrupt

    class Faulty(MetricsAccumulator):
        def prepare(self, *args, **kwargs):
            state["prepare"] += 1
            fire("prepare", "prepare_start")
            out = super().prepare(*args, **kwargs)
            fire("prepare", "prepare_end")
            return out

        def commit(self, new):
            state["commit"] += 1
            fire("commit", "commit_start")
            super().commit(new)
            fire("commit", "commit_end")

    copy_logs = core._copy_logs

    def faulty_copy(logs, buf, log_idx, lo, s0, k_last):
        state["logs"] += 1
        if stage == "logs_middle" and state["logs"] == at_call and not state["fired"]:
            first = dict(list(logs.items())[:1])  # one signal copied, then the interrupt
            copy_logs(first, buf, log_idx, lo, s0, k_last)
            fire("logs", "logs_middle")
        copy_logs(logs, buf, log_idx, lo, s0, k_last)
        fire("logs", "logs_end")

    monkeypatch.setattr(core, "MetricsAccumulator", Faulty)
    monkeypatch.setattr(core, "_copy_logs", faulty_copy)
    if stage.startswith("logs"):  # a full float64 log is written in place: copy it instead
        monkeypatch.setattr(core, "_direct_logs", lambda *args: frozenset())
    return state


class SlowFuzzyCTC(pf.control.controllers.ComputedTorqueController):
    """The fuzzy CTC made 0.2 ms slower a step: a run whose length no machine shortens."""

    def torque(self, t, q, v, q_d, v_d, a_d):
        time.sleep(2e-4)
        return super().torque(t, q, v, q_d, v_d, a_d)


def _check_against_own_logs(part: pf.BatchResult) -> None:
    assert part.interrupted
    for i in range(part.n_plants):
        again = pf.compute_metrics(part.plant(i), band=part.band, transient=part.transient)
        for name in METRIC_NAMES:
            np.testing.assert_allclose(
                part.metrics[name][i], getattr(again, name), rtol=1e-12, atol=0, err_msg=name
            )


class PythonFuzzyCTC(pf.control.controllers.ComputedTorqueController):
    """The fuzzy CTC through its own torque(): the kernel runs it as a Python callback."""

    def torque(self, t, q, v, q_d, v_d, a_d):
        return super().torque(t, q, v, q_d, v_d, a_d)


@pytest.mark.parametrize("law", ["compiled", "python callback"])
@pytest.mark.parametrize("stage", STAGES)
def test_an_interrupt_anywhere_in_the_flush_counts_each_step_once(puma, monkeypatch, stage, law):
    plants = [puma.perturbed(mass_scale=s) for s in (0.9, 1.1)]
    state = _inject(monkeypatch, stage, at_call=2)  # the flush at step 2000
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ctrl = pf.fuzzy_ctc(puma)
        if law == "python callback":
            ctrl = PythonFuzzyCTC(puma, scheduler=pf.paper_scheduler())
        part = pf.simulate_batch(
            plants,
            ctrl,
            "paper",
            T_FINAL,
            DT,
            workers=1,
            progress=False,
            on_interrupt="return",
        )
    assert part.meta["law"] == law
    assert state["fired"]
    assert part.n_steps == 2000  # the chunk interrupted is counted by the final flush
    _check_against_own_logs(part)


def test_the_accumulator_is_unchanged_by_an_abandoned_prepare():
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 11)
    e, tau = rng.normal(size=(2, 11, 2, 3))
    band = np.full(3, 0.1)
    acc = MetricsAccumulator(2, 3, band, 0.5, 0.0)
    acc.update(t[:6], e[:6], tau[:6], True)
    before = {k: np.copy(v) for k, v in vars(acc).items() if isinstance(v, np.ndarray)}
    acc.prepare(t[5:], e[5:], tau[5:], False, mark=10)  # prepared, never committed
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(acc, k), v)
    assert acc.mark == -1
    acc.commit(acc.prepare(t[5:], e[5:], tau[5:], False, mark=10))
    whole = MetricsAccumulator(2, 3, band, 0.5, 0.0)
    whole.update(t, e, tau, True)
    assert acc.mark == 10
    for k, v in whole.finish().items():
        np.testing.assert_array_equal(acc.finish()[k], v)


@pytest.mark.slow  # a real SIGINT, 3 s into the run
def test_ctrl_c_with_two_workers_ends_every_row_at_the_same_step(puma):
    """SIGINT to the parent: the workers agree on one step; metrics equal the logs' own."""
    import os
    import signal
    import threading

    plants = [puma.perturbed(mass_scale=s) for s in np.linspace(0.8, 1.2, 8)]
    timer = threading.Timer(3.0, os.kill, (os.getpid(), signal.SIGINT))  # setup: about 1 s
    timer.start()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            part = pf.simulate_batch(
                plants,
                SlowFuzzyCTC(puma, scheduler=pf.paper_scheduler()),
                "paper",
                100.0,  # s: at least 20 s of work (SlowFuzzyCTC), so the SIGINT lands inside
                DT,
                workers=2,
                progress=False,
                on_interrupt="return",
            )
    except KeyboardInterrupt:  # pragma: no cover - the signal arrived outside the run
        pytest.skip("SIGINT arrived outside simulate_batch")
    finally:
        timer.cancel()
    steps = part.meta["steps_per_worker"]
    assert len(set(steps)) == 1 and 0 < steps[0] < 100_000, steps
    _check_against_own_logs(part)
