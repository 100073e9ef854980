"""The fork pool: workers die with their parent; no fork inside a daemonic process.

The parent here is a child Python process of the test that runs a long batch (600 s of
simulated time, minutes of work) with 2 workers and reports its workers' PIDs, found from
/proc (the parent PID field of /proc/<pid>/stat). The test then kills that parent and checks
by PID that every worker is gone within a few seconds: not in /proc, or a zombie (it has
exited; whether someone reaps it is up to the init process of the machine). Start times
from /proc guard against a PID reused meanwhile.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import puma_fuzzy as pf

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="parent-death signal and /proc are Linux"
)

START_TIMEOUT = 120.0  # s: the child imports puma_fuzzy (numba) and forks its workers
DEATH_TIMEOUT = 5.0  # s: "within a few seconds"

CHILD = textwrap.dedent(
    """
    import os, sys, threading, time
    import puma_fuzzy as pf

    out, me = sys.argv[1], os.getpid()

    def children():
        kids = []
        for d in os.listdir("/proc"):
            if d.isdigit():
                try:
                    with open(f"/proc/{d}/stat") as f:
                        s = f.read()
                except OSError:
                    continue
                if int(s[s.rindex(")") + 2 :].split()[1]) == me:
                    kids.append(int(d))
        return kids

    def report():  # write the workers' PIDs once both are running
        while True:
            kids = children()
            if len(kids) >= 2:
                with open(out + ".tmp", "w") as f:
                    f.write(" ".join(map(str, kids)))
                os.replace(out + ".tmp", out)
                return
            time.sleep(0.01)

    threading.Thread(target=report, daemon=True).start()
    puma = pf.load_puma()
    pf.simulate_batch(
        [puma] * 4, pf.fuzzy_ctc(puma), "paper", 600.0, 1e-3,
        workers=2, log_every=0, progress=False,
    )
    sys.exit(3)  # not reached: the test kills this process long before
    """
)


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, parent PID, start time in clock ticks) of a process, or None if gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            s = f.read()
    except OSError:
        return None
    fields = s[s.rindex(")") + 2 :].split()
    return fields[0], int(fields[1]), int(fields[19])


def _alive(pid: int, start: int) -> bool:
    st = _stat(pid)
    return st is not None and st[2] == start and st[0] not in ("Z", "X")


def _wait_for(predicate, timeout: float, step: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return predicate()


@pytest.mark.slow  # a child interpreter and its workers, killed: 2-3 s
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_workers_die_with_a_killed_parent(tmp_path, sig):
    pid_file = tmp_path / "workers.txt"
    err = open(tmp_path / "stderr.txt", "w")  # closed in finally
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(pid_file)], stdout=subprocess.DEVNULL, stderr=err
    )
    workers: dict[int, int] = {}
    try:
        started = _wait_for(lambda: pid_file.exists() or child.poll() is not None, START_TIMEOUT)
        if child.poll() is not None or not started:
            err.flush()
            pytest.fail(
                f"the batch process did not start its workers (exit {child.poll()}):\n"
                + (tmp_path / "stderr.txt").read_text()[-3000:]
            )
        pids = [int(x) for x in pid_file.read_text().split()]
        assert len(pids) == 2  # one per worker, nothing else forked
        for pid in pids:
            st = _stat(pid)
            assert st is not None and st[1] == child.pid and st[0] not in ("Z", "X")
            workers[pid] = st[2]
        child.send_signal(sig)
        assert child.wait(timeout=10.0) == -sig
        gone = _wait_for(lambda: not any(_alive(p, s) for p, s in workers.items()), DEATH_TIMEOUT)
        left = {p: _stat(p) for p, s in workers.items() if _alive(p, s)}
        assert gone, f"workers still alive {DEATH_TIMEOUT} s after the parent's death: {left}"
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        for pid, start in workers.items():  # never leave a worker computing
            if _alive(pid, start):
                os.kill(pid, signal.SIGKILL)
        err.close()


# ---------------------------------------------------------------------------- daemonic
def _no_fork():
    raise AssertionError("os.fork called inside a daemonic process")


def _daemon_run(conn, plants, ctrl):
    os.fork = _no_fork  # this process may not fork: any attempt fails loudly
    try:
        res = pf.simulate_batch(plants, ctrl, "paper", 0.2, 1e-3, workers=2, progress=False)
        conn.send(("ok", res.meta["workers"], np.array(res.q), np.array(res.tau)))
    except BaseException as exc:  # report everything to the test
        conn.send(("error", repr(exc)))
    finally:
        conn.close()


def test_no_fork_inside_a_daemonic_process(puma):
    plants = [puma.perturbed(mass_scale=s) for s in (0.8, 1.0, 1.2, 1.4)]
    ctrl = pf.fuzzy_ctc(puma)
    ctx = mp.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_daemon_run, args=(send, plants, ctrl), daemon=True)
    p.start()
    send.close()
    try:
        assert recv.poll(60.0), "the daemonic process gave no answer"
        out = recv.recv()
    finally:
        p.join(10.0)
        if p.is_alive():
            p.kill()
            p.join()
    assert out[0] == "ok", out[1]
    assert out[1] == 1  # fell back to one process
    ref = pf.simulate_batch(plants, ctrl, "paper", 0.2, 1e-3, workers=1, progress=False)
    np.testing.assert_array_equal(out[2], ref.q)
    np.testing.assert_array_equal(out[3], ref.tau)
    assert p.exitcode == 0
