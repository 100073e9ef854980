"""The simulator against a reference loop written from its documentation (tests/reference_loop.py).

Every case runs ``pf.simulate`` (B = 1) or ``pf.simulate_batch`` (B = 3 perturbed Pumas, one
or two workers: two split the rows 2 + 1, so the second worker's plants, controller rows,
noise streams and sensor state are sliced with an offset) and the oracle on the same inputs,
and asks every logged signal (q, v, a, tau, Kp, Kv, tau_ext) to agree to 1e-12 of its scale
(1 + max |x|). The oracle calls each controller's own public ``command`` and
``logged_gains`` on its own Pinocchio rows, so it checks the loop (integrators, hold,
noise, sensor, delay, saturation, disturbances, model mismatch, rows and workers), and, for
the built-in laws that the simulator evaluates its own way, that they equal the controller's
``command``; the ``ctc_law`` cases compute the computed-torque law in the oracle itself.

The table is a covering design, not the full product: every pair of levels of integrator x
control x controller x noise x sensor x saturation x rows (B = 1; B = 3 with one worker;
B = 3 with two) appears in some case (``test_the_cases_cover_every_pair``), plus cases for
what pairs miss: a sensor under Euler with continuous control (sampled at dt), runs that
cross a chunk boundary (1000 steps), the law computed by the oracle, per-row gains and gain
scales, controller models given per plant, shared and per-plant disturbances and noise.
``test_the_oracle_tells_every_setting_apart`` shows that each setting moves the numbers by
far more than the tolerance, so no comparison here passes by accident.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy import GainScheduler
from tests.reference_loop import FixedGainCTC, bound, noise_of, reference_run

DT = 1e-3  # s: 1 kHz
T_RUN = 0.12  # s: N = 120 steps
CHUNK_MAX = 1000  # steps per chunk in this module (conftest): the runs cross chunk boundaries
T_LONG = 1.1  # s: N = 1100 steps, chunks of 1000 and 100 steps
B = 3  # plants of a batch
HOLD = 3  # control period of the ZOH cases, in steps
TOL = 1e-12  # of each signal's scale, 1 + max |x|
LIMIT = [30.0, 100.0, 10.0]  # N m: binds for every controller here
COUNTS = 2**12  # encoder counts per revolution: coarse, so the quantisation shows
NOISE_STD = (2e-4, 2e-3)  # rad, rad/s
SIGNALS = ("q", "v", "a", "tau", "Kp", "Kv", "tau_ext")
QUIET = dict(progress=False)
REFERENCE = pf.PaperTrajectory()


class SlidingMode(pf.Controller):
    r"""A user's law, a plain Controller subclass (what a user writes in a notebook).

    .. math::
        s = \dot e + \lambda e,\quad
        \tau = \hat M(q)(\ddot q_d + \lambda \dot e + k \tanh(s / \phi)) + \hat C \dot q
        + \hat G + \hat F

    ``lam`` (1/s): (n,) or (B, n), one row per plant. It logs no gains (NaN in the log).
    """

    row_parameters = ("lam",)

    def __init__(self, robot, lam=20.0, k=60.0, phi=0.5, **kwargs):
        super().__init__(robot, **kwargs)
        lam = np.asarray(lam, dtype=np.float64)
        self.lam = np.broadcast_to(lam, lam.shape if lam.ndim == 2 else (robot.nv,)).copy()
        self.k, self.phi = float(k), float(phi)

    def torque(self, t, q, v, q_d, v_d, a_d):
        e, ed = q_d - q, v_d - v
        a_ref = a_d + self.lam * ed + self.k * np.tanh((ed + self.lam * e) / self.phi)
        return self.model_for(q.shape[0]).inverse_dynamics(q, v, a_ref, friction=True)


class ErrorScaledGains(GainScheduler):
    """A user's gain scheduler in Python: Kp, Kv grow with |e| (1/s^2, 1/s)."""

    n_joints = 3

    def gains(self, e, edot):
        return 300.0 + 4e4 * np.abs(e), 35.0 + 50.0 * np.abs(edot)


USER_LAM = np.array([[15.0, 20.0, 25.0], [30.0, 12.0, 18.0], [22.0, 28.0, 10.0]])  # 1/s
ROW_KP = np.array([[250.0, 400.0, 320.0], [500.0, 280.0, 360.0], [300.0, 350.0, 600.0]])
ROW_KV = np.array([[30.0, 40.0, 36.0], [45.0, 33.0, 38.0], [35.0, 37.0, 50.0]])
KV_SCALE = np.array([[0.8, 0.9, 1.0], [1.0, 1.1, 1.2], [1.25, 0.7, 1.0]])  # per row and joint


def make_controller(law, robot, saturate, rows):
    """The controller of a case (rows: B of the batch, for per-row parameters)."""
    kw = dict(torque_limit=LIMIT if saturate else None)
    if law in ("ctc", "ctc_law"):
        return pf.classical_ctc(robot, **kw)
    if law == "fuzzy":
        return pf.fuzzy_ctc(robot, **kw)
    if law == "pdg":
        return pf.pd_gravity(robot, friction_compensation=rows > 1, **kw)
    if law == "ctc_nofc":
        return pf.classical_ctc(robot, friction_compensation=False, **kw)
    if law == "user":
        return SlidingMode(robot, lam=USER_LAM if rows > 1 else USER_LAM[0], **kw)
    if law == "user_scheduler":
        return pf.ComputedTorqueController(robot, scheduler=ErrorScaledGains(), **kw)
    # "user_numba": a user's law compiled with numba (the controller callback of the
    # compiled loop) goes here
    raise AssertionError(law)


@dataclass(frozen=True)
class Case:
    """One run: the pairwise factors first, then the settings the pairs do not cover."""

    integrator: str  # "euler" or "rk4"
    control: str  # "continuous" or "zoh" (hold HOLD, or ``hold``)
    law: str  # ctc, fuzzy, pdg, user; ctc_law (the oracle's own CTC), user_scheduler, ...
    noise: str  # "", "own" (simulate; a list of B for a batch), "shared", "sensor"
    sensor: str  # "" or parts joined by "+": enc, diff, filter, delay
    saturate: bool
    rows: str  # "1" (simulate), "3w1", "3w2" (simulate_batch, B = 3, 1 or 2 workers)
    disturbance: str = ""  # "", "sine" (shared), "steps" (one per plant)
    model: str = "shared"  # the controller's model: "shared", "plant", "believed" (a list)
    gains: str = ""  # "", "rows" (Kp, Kv per row), "kv_scale"
    t_final: float = T_RUN
    hold: int = HOLD

    @property
    def id(self):
        parts = [self.integrator, self.control, self.law, self.noise and "noise-" + self.noise,
                 self.sensor and "sensor-" + self.sensor, self.saturate and "sat",
                 "B" + self.rows, self.disturbance, self.model if self.model != "shared" else "",
                 self.gains, f"{self.t_final:g}s" if self.t_final != T_RUN else ""]  # fmt: skip
        return "-".join(p for p in parts if p)


# The pairwise table (integrator, control, law, noise, sensor, saturate, rows), then the rest.
CASES = [
    Case("euler", "zoh", "ctc", "", "", True, "1"),
    Case("rk4", "continuous", "fuzzy", "own", "enc", True, "1", disturbance="sine"),
    Case("euler", "continuous", "pdg", "", "", False, "1"),
    Case("rk4", "zoh", "user", "", "enc+diff+filter+delay", False, "1"),
    Case("rk4", "continuous", "ctc", "shared", "enc", False, "3w1", model="plant"),
    Case("euler", "zoh", "fuzzy", "", "", False, "3w1", disturbance="steps", gains="kv_scale"),
    Case("rk4", "continuous", "pdg", "", "", False, "3w1", disturbance="sine", gains="rows"),
    Case("euler", "zoh", "user", "own", "", True, "3w1", model="believed"),
    Case("rk4", "zoh", "ctc", "own", "", True, "3w2", gains="rows"),
    Case("euler", "zoh", "fuzzy", "", "filter+delay", True, "3w2", model="plant"),
    Case("euler", "zoh", "pdg", "sensor", "enc+diff", True, "3w2", disturbance="steps"),
    Case("rk4", "continuous", "user", "", "", False, "3w2"),
    # a sampled sensor under Euler with continuous control (period dt)
    Case("euler", "continuous", "fuzzy", "own", "enc+diff+filter+delay", True, "1"),
    Case("euler", "continuous", "ctc", "shared", "enc+filter", False, "3w2", model="believed"),
    # the law computed by the oracle itself (per-row gains for the batch)
    Case("euler", "zoh", "ctc_law", "own", "enc+delay", True, "1", disturbance="sine"),
    Case("rk4", "continuous", "ctc_law", "shared", "", True, "3w2", model="plant", gains="rows"),
    # CTC without friction compensation; a user's gain scheduler in Python inside the CTC
    Case("rk4", "zoh", "ctc_nofc", "own", "", True, "3w1", model="plant"),
    Case("euler", "continuous", "user_scheduler", "own", "", True, "3w1"),
    # chunk boundaries: control updates, noise blocks and the sensor state cross them
    Case(
        "euler", "zoh", "fuzzy", "own", "enc+diff+filter+delay", True, "1", t_final=T_LONG, hold=7
    ),
    Case("rk4", "zoh", "pdg", "shared", "enc+delay", True, "3w2", "steps", t_final=T_LONG),
    # Case("euler", "continuous", "user_numba", "own", "enc", True, "3w2"),  # a user's numba law
]


@pytest.fixture(scope="module")
def plants(puma):
    """Three plants with their own masses, inertias, friction and payload (PlantUncertainty)."""
    uncertainty = pf.PlantUncertainty(
        mass_scale=pf.Uniform(0.7, 1.3),
        inertia_scale=pf.Uniform(0.7, 1.3),
        friction_scale=pf.Uniform(0.4, 1.8),
        payload_mass=pf.Uniform(0.0, 2.0),
    )
    table = uncertainty.sample(B, 2026, n_bodies=3, n_joints=3)
    return uncertainty.plants(puma, table)


@pytest.fixture(scope="module")
def start():
    """(q0, v0) of the three plants, rad and rad/s."""
    rng = np.random.default_rng(81)
    return rng.uniform(-0.06, 0.06, (B, 3)), rng.uniform(-0.2, 0.2, (B, 3))


def make_sensor(parts, noise=None):
    parts = parts.split("+")
    return pf.Sensor(
        counts_per_rev=COUNTS if "enc" in parts else None,
        velocity="difference" if "diff" in parts else "sensor",
        velocity_cutoff=80.0 if "filter" in parts else None,  # Hz
        delay=int("delay" in parts),
        noise=noise,
    )


def disturbances(kind, rows):
    if kind == "sine":
        return pf.SinusoidDisturbance([8.0, 15.0, 4.0], frequency=7.0)  # N m, Hz
    if kind == "steps":  # plant i: its own step, at its own time
        return [
            pf.StepDisturbance([5.0 * i, -10.0, 2.0 + i], t_start=0.03 * i) for i in range(rows)
        ]
    return None


def run_case(case, puma, plants, start):
    """(the simulator's result as B SimulationResults, the oracle's log) of a case."""
    rows = 1 if case.rows == "1" else B
    plant_list = plants[:rows] if rows > 1 else [plants[1]]
    q0, v0 = (x[:rows] if rows > 1 else x[1:2] for x in start)
    ctrl = make_controller(case.law, puma, case.saturate, rows)
    std_v = 0.0 if "diff" in case.sensor else NOISE_STD[1]
    noise = pf.MeasurementNoise(NOISE_STD[0], std_v, seed=41) if case.noise else None
    own = [pf.MeasurementNoise(NOISE_STD[0], std_v, seed=50 + i) for i in range(rows)]
    in_sensor = noise if case.noise == "sensor" else None
    sensor = make_sensor(case.sensor, in_sensor) if case.sensor else None
    dist = disturbances(case.disturbance, rows)
    believed = [p.perturbed(mass_scale=1.1, friction_scale=0.8) for p in plant_list]
    models = {"shared": [puma] * rows, "plant": plant_list, "believed": believed}[case.model]
    extra = {}
    if case.gains == "rows":
        extra = dict(Kp=ROW_KP[:rows], Kv=ROW_KV[:rows])
    elif case.gains == "kv_scale":
        extra = dict(kv_scale=KV_SCALE[:rows])
    zoh = dict(control="zoh", control_dt=case.hold * DT) if case.control == "zoh" else {}
    kw = dict(integrator=case.integrator, disturbance=dist, sensor=sensor, **zoh, **QUIET)
    if rows == 1:
        assert case.model == "shared" and not extra
        res = pf.simulate(plant_list[0], ctrl, REFERENCE, case.t_final, DT, q0=q0[0], v0=v0[0],
                          noise=own[0] if case.noise == "own" else None, **kw)  # fmt: skip
        got = [res]
        streams = [noise_of(noise if case.noise == "sensor" else own[0])]
    else:
        res = pf.simulate_batch(
            plant_list, ctrl, REFERENCE, case.t_final, DT, q0=q0, v0=v0,
            noise={"own": own, "shared": noise, "sensor": None, "": None}[case.noise],
            controller_model=believed if case.model == "believed" else case.model,
            workers=int(case.rows[-1]), **extra, **kw,
        )  # fmt: skip
        assert res.meta["workers"] == int(case.rows[-1]) and res.n_plants == rows
        got = [res.plant(i) for i in range(rows)]
        streams = [noise_of(own[i]) if case.noise == "own" else noise_of(noise, i)
                   for i in range(rows)] if case.noise else None  # fmt: skip
    streams = streams if case.noise else None
    if case.law == "ctc_law":  # the oracle's own computed-torque law
        gains = (extra["Kp"], extra["Kv"]) if extra else (300.0, 35.0)  # 1/s^2, 1/s
        law = FixedGainCTC(models, *gains, torque_limit=LIMIT if case.saturate else None)
    else:
        law = bound(ctrl.with_rows(**extra) if extra else ctrl, models)
    ref = reference_run(
        plant_list, law, REFERENCE, case.t_final, DT, integrator=case.integrator,
        hold=case.hold if case.control == "zoh" else None, q0=q0, v0=v0, disturbance=dist,
        noise=streams, sensor=sensor,
    )  # fmt: skip
    return res, got, ref


def scaled_error(got, ref, b):
    """max |got - ref| / (1 + max |ref|) of each signal of plant b (NaN must match NaN)."""
    out = {}
    for name in SIGNALS:
        x, y = np.asarray(getattr(got, name)), ref[name][:, b]
        assert x.shape == y.shape, name
        same_nan = np.array_equal(np.isnan(x), np.isnan(y))
        diff = np.abs(np.where(np.isnan(y), 0.0, x - y))
        out[name] = np.inf if not same_nan else diff.max() / (1.0 + np.nanmax(np.abs(y), initial=0))
    return out


def assert_matches_oracle(got, ref, what=""):
    for b, r in enumerate(got):
        np.testing.assert_array_equal(r.t, ref["t"])
        err = scaled_error(r, ref, b)
        bad = {k: f"{x:.2e}" for k, x in err.items() if not x <= TOL}
        assert not bad, f"{what} plant {b}: scaled errors {bad} > {TOL}"


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_the_simulator_runs_the_documented_loop(case, puma, plants, start):
    res, got, ref = run_case(case, puma, plants, start)
    assert_matches_oracle(got, ref, case.id)
    tau = np.abs(ref["tau"])
    if case.saturate:  # the limit binds, and is never exceeded
        assert (tau <= np.asarray(LIMIT)).all() and (tau == np.asarray(LIMIT)).any()
    if case.control == "zoh":  # held: the torque changes only at control updates
        steps = np.flatnonzero(np.abs(np.diff(ref["tau"], axis=0)).max(axis=(1, 2)) > 0) + 1
        assert steps.size > 0 and (steps % case.hold == 0).all()
    if case.rows != "1":  # the streaming metrics are those of the log
        for i, r in enumerate(got):
            want, have = pf.compute_metrics(r), res.plant_metrics(i)
            for name in ("rms_error", "max_error", "iae", "peak_torque", "torque_variation"):
                np.testing.assert_allclose(getattr(have, name), getattr(want, name),
                                           rtol=1e-12, atol=1e-15, err_msg=name)  # fmt: skip


def test_the_cases_cover_every_pair():
    """Every pair of levels of the seven factors appears in some case (B = 1 has one worker)."""
    factors = {
        "integrator": ("euler", "rk4"),
        "control": ("continuous", "zoh"),
        "law": ("ctc", "fuzzy", "pdg", "user"),
        "noise": (False, True),
        "sensor": (False, True),
        "saturate": (False, True),
        "rows": ("1", "3w1", "3w2"),
    }

    def levels(c):
        return dict(integrator=c.integrator, control=c.control, law=c.law, noise=bool(c.noise),
                    sensor=bool(c.sensor), saturate=c.saturate, rows=c.rows)  # fmt: skip

    seen = [levels(c) for c in CASES]
    for (f, xs), (g, ys) in itertools.combinations(factors.items(), 2):
        for x, y in itertools.product(xs, ys):
            assert any(s[f] == x and s[g] == y for s in seen), (f, x, g, y)


# ---------------------------------------------------------------------------- the guard
RICH = Case("euler", "zoh", "fuzzy", "own", "enc+diff+filter+delay", True, "1", "sine")


def test_the_oracle_tells_every_setting_apart(puma, plants, start):
    """Each setting of the oracle, changed alone, moves it away from the simulator's run by
    far more than the tolerance: the comparisons above cannot pass by accident."""
    _, got, ref = run_case(RICH, puma, plants, start)
    assert_matches_oracle(got, ref)
    ctrl = make_controller("fuzzy", puma, True, 1)
    q0, v0 = start[0][1:2], start[1][1:2]
    noise = pf.MeasurementNoise(NOISE_STD[0], 0.0, seed=50)
    base = dict(integrator="euler", hold=HOLD, q0=q0, v0=v0, disturbance=disturbances("sine", 1),
                noise=[noise_of(noise)], sensor=make_sensor(RICH.sensor))  # fmt: skip
    sensor = base["sensor"]
    changes = {
        "integrator": dict(integrator="rk4"),
        "hold": dict(hold=HOLD + 1),
        "continuous": dict(hold=None),
        "initial position": dict(q0=np.zeros((1, 3))),
        "initial velocity": dict(v0=np.zeros((1, 3))),
        "disturbance": dict(disturbance=None),
        "no noise": dict(noise=None),
        "the spawned stream": dict(noise=[noise_of(noise, 0)]),
        "no encoder": dict(sensor=make_sensor("diff+filter+delay")),
        "sensor velocity": dict(sensor=make_sensor("enc+filter+delay")),
        "no filter": dict(sensor=make_sensor("enc+diff+delay")),
        "no delay": dict(sensor=make_sensor("enc+diff+filter")),
        "no sensor": dict(sensor=None),
        "another plant": dict(plants=[plants[2]]),
        "the plant as the controller's model": dict(models=[plants[1]]),
        "no saturation": dict(law=bound(make_controller("fuzzy", puma, False, 1), [puma])),
        "fixed gains": dict(law=bound(make_controller("ctc", puma, True, 1), [puma])),
    }
    assert sensor.delay and sensor.velocity_cutoff and sensor.counts_per_rev
    for what, change in changes.items():
        kw = {**base, **change}
        models = kw.pop("models", [puma])
        law = kw.pop("law", bound(ctrl, models))
        other = reference_run(kw.pop("plants", [plants[1]]), law, REFERENCE, T_RUN, DT, **kw)
        err = scaled_error(got[0], other, 0)
        assert max(err.values()) > 1e3 * TOL, (what, err)


# ---------------------------------------------------------------------------- more laws
def check(plant_list, ctrl, reference=REFERENCE, t_final=T_RUN, *, models=None, noise=None,
          q0=None, v0=None, workers=1, hold=None, sensor=None, what=""):  # fmt: skip
    """Run ``simulate`` (one plant, its noise's own stream) or ``simulate_batch`` (shared
    noise, the controller's model ``models``: None for ``ctrl.robot``, else one per plant)
    and the oracle; assert they agree. Return the simulator's plant results."""
    rows = len(plant_list)
    zoh = dict(control="zoh", control_dt=hold * DT) if hold else {}
    kw = dict(q0=q0, v0=v0, noise=noise, sensor=sensor, **zoh, **QUIET)
    if rows == 1 and models is None:
        got = [pf.simulate(plant_list[0], ctrl, reference, t_final, DT, **kw)]
        streams = None if noise is None else [noise_of(noise)]
    else:
        model = "shared" if models is None else models
        res = pf.simulate_batch(plant_list, ctrl, reference, t_final, DT, controller_model=model,
                                workers=workers, **kw)  # fmt: skip
        assert res.meta["workers"] == workers
        got = [res.plant(i) for i in range(rows)]
        streams = None if noise is None else [noise_of(noise, i) for i in range(rows)]
    robots = [ctrl.robot] * rows if models is None else models
    n = plant_list[0].nv
    ref = reference_run(
        plant_list, bound(ctrl, robots), reference, t_final, DT, hold=hold,
        q0=None if q0 is None else np.broadcast_to(q0, (rows, n)),
        v0=None if v0 is None else np.broadcast_to(v0, (rows, n)), noise=streams, sensor=sensor,
    )  # fmt: skip
    assert_matches_oracle(got, ref, what)
    return got


@pytest.mark.parametrize(
    "make",
    [
        lambda: pf.paper_scheduler(mode="signed"),
        lambda: pf.paper_scheduler(tabulate=False),
        lambda: pf.paper_scheduler(n_points=101),
        lambda: pf.paper_scheduler(G1=[50.0, 30.0, 80.0], Kp_max=[900.0, 1500.0, 1100.0]),
        lambda: pf.zhao_scheduler(),
        lambda: pf.zhao_scheduler(and_method="prod"),
    ],
    ids=["signed", "general_kernel", "discretised", "per_joint", "zhao", "zhao_prod"],
)
def test_every_fuzzy_scheduler_runs_its_own_command(puma, plants, start, make):
    """The fused kernels (one-input tables, the general kernel, two inputs) in a closed loop,
    one plant and a batch, equal the scheduler's command evaluated by the oracle."""
    ctrl = pf.fuzzy_ctc(puma, scheduler=make(), torque_limit=LIMIT)
    noise = pf.MeasurementNoise(*NOISE_STD, seed=3)
    q0 = start[0]
    (one,) = check(plants[:1], ctrl, t_final=0.25, noise=noise, q0=q0[0])
    assert np.ptp(one.Kp[1:], axis=0).min() > 1.0  # 1/s^2: the gains are scheduled
    check(plants, ctrl, noise=noise, q0=q0, hold=HOLD, models=plants)


def test_tabulated_schedulers_get_the_fast_stage_and_the_others_the_general_one(puma):
    from puma_fuzzy.control import laws

    for make, stage in [
        (pf.paper_scheduler, laws.fuzzy_gains),
        (lambda: pf.paper_scheduler(mode="signed"), laws.fuzzy_gains),
        (lambda: pf.paper_scheduler(tabulate=False), laws.fuzzy_gains_general),
        (pf.zhao_scheduler, laws.fuzzy_gains_general),  # two-input rule bases
    ]:
        assert pf.fuzzy_ctc(puma, scheduler=make()).law_stage(1).gains is stage


def family_params(family, rows=B, seed=2):
    """(rows, 3) parameters drawn from the family's space; the peaks in runs of 1 and 2 rows."""
    rng = np.random.default_rng(seed)
    params = {}
    for name, p in family.space.items():
        lo, hi = (np.log(p.low), np.log(p.high)) if p.log else (p.low, p.high)
        x = rng.uniform(lo, hi, (rows, 1))
        x = np.exp(x) if p.log else x
        if p.step:
            x = p.low + np.round((x - p.low) / p.step) * p.step
        params[name] = np.repeat(x, 3, axis=1)
    if "peak" in params:  # a stacked scheduler of two blocks; two workers cut the second
        params["peak"][:1], params["peak"][1:] = 0.3, 0.6
    return params


@pytest.mark.parametrize("family", [pf.FuzzyFamily(), pf.RampFamily()], ids=["fuzzy", "ramp"])
def test_the_tuner_families_run_their_own_command(puma, plants, start, family):
    """One controller of B candidates (stacked per-row schedulers), split between workers."""
    ctrl = family.build(puma, family_params(family), torque_limit=LIMIT)
    noise = pf.MeasurementNoise(NOISE_STD[0], 0.0, seed=5)
    kw = dict(q0=start[0], v0=start[1], noise=noise, hold=HOLD, workers=2, what=family.name)
    check(plants, ctrl, **kw)
    check(plants, ctrl, sensor=make_sensor("enc+diff+filter+delay"), **kw)


def test_per_row_and_stacked_schedulers_run_their_own_command(puma, plants, start):
    from puma_fuzzy.control.stacked import StackedScheduler

    G1 = np.full((2, 3), 50.0) * np.array([[0.8], [1.3]])  # 1/rad
    per_row = pf.paper_scheduler(G1=G1)
    stacked = StackedScheduler(
        [per_row, pf.RampScheduler(3, Kp_max=900.0)], sizes=[2, 1]
    )  # fmt: skip
    for (sched, rows), hold in itertools.product(((per_row, 2), (stacked, B)), (None, HOLD)):
        ctrl = pf.fuzzy_ctc(puma, scheduler=sched)
        check(plants[:rows], ctrl, q0=start[0][:rows], v0=start[1][:rows], workers=2, hold=hold)


def test_a_limit_on_some_joints_only(puma, plants, start):
    """torque_limit with inf on one joint: that joint is free, the others clipped."""
    ctrl = pf.classical_ctc(puma, torque_limit=[30.0, np.inf, 10.0])  # N m
    got = check(plants, ctrl, q0=start[0], workers=2)
    tau = np.abs(np.stack([r.tau for r in got]))
    assert tau[..., 1].max() > 100.0 and (tau[..., [0, 2]] <= [30.0, 10.0]).all()
    assert (tau[..., 0] == 30.0).any() and (tau[..., 2] == 10.0).any()


def test_an_ideal_sensor_is_no_sensor_and_its_noise_is_noise(puma, plants, start):
    """Sensor(noise=N) runs as noise=N (the seed's own stream for one plant)."""
    noise = pf.MeasurementNoise(*NOISE_STD, seed=13)
    ctrl = pf.fuzzy_ctc(puma)
    got = pf.simulate(plants[0], ctrl, REFERENCE, T_RUN, DT, q0=start[0][0],
                      sensor=pf.Sensor(noise=noise), **QUIET)  # fmt: skip
    ref = reference_run(plants[:1], bound(ctrl, [puma]), REFERENCE, T_RUN, DT,
                        q0=start[0][:1], noise=[noise_of(noise)], sensor=pf.Sensor())  # fmt: skip
    assert_matches_oracle([got], ref)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_other_arms(name, ur5, panda):
    """Six and nine joints (Panda's prismatic fingers): one plant and three perturbed ones."""
    robot = {"ur5": ur5, "panda": panda}[name]
    nb = robot.model.njoints - 1
    qf = np.where(np.isfinite(robot.q_max), 0.5 * (robot.q_min + robot.q_max), 0.3)
    ref = pf.QuinticTrajectory(qf - 0.01, qf + 0.01, 0.1)
    plants = [robot.perturbed(mass_scale=np.linspace(0.8, 1.2, nb) ** k) for k in (1, -1, 2)]
    check(plants[:1], pf.classical_ctc(robot), ref, 0.1, q0=qf - 0.015, what=name)
    ctrl = pf.pd_gravity(robot, friction_compensation=True)
    check(plants, ctrl, ref, 0.1, q0=qf - 0.015, models=plants, workers=2, what=name)
