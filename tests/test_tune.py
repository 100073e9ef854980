"""pf.tune and its parts: families with per-row parameters, conditions, cost terms, results."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.control.ramp_scheduler import RampScheduler
from puma_fuzzy.control.stacked import StackedController
from puma_fuzzy.errors import ConfigurationError
from puma_fuzzy.studies.conditions import Conditions
from puma_fuzzy.studies.cost import Cost, term_values
from puma_fuzzy.studies.families import FixedGains, FuzzyFamily, Param, RampFamily
from puma_fuzzy.studies.tune import Evaluation, evaluate, evaluate_candidates, tune

pytest.importorskip("optuna")

ROBOT = pf.load_puma()
UR5 = pf.load_robot("ur5")
HOLD = pf.CallableTrajectory(lambda t: (np.zeros(3), np.zeros(3), np.zeros(3)), n_joints=3)


def _exact_step(e0, **kw):
    """Exact model, constant reference, step initial error e0 (rad): e'' + Kv e' + Kp e = 0."""
    return Conditions.make(ROBOT, errors=np.atleast_2d(e0), trajectory=HOLD, **kw)


@pytest.mark.slow
def test_tune_finds_the_closed_form_ise_optimum():
    # ISE = e0^2 (Kv^2 + Kp) / (2 Kp Kv) from rest, minimised over Kv at Kv = sqrt(Kp)
    e0 = np.deg2rad([2.0, -3.0, 4.0])
    Kp = np.array([100.0, 400.0, 900.0])
    cond = _exact_step(e0, t_final=1.5, dt=4e-3, integrator="rk4")
    w = np.sqrt(Kp) / e0**2  # each joint's optimum ISE weighs 1
    fam = FixedGains(Kp=Kp, Kv=Param(2.0, 200.0, log=True, per_joint=True))
    res = tune(fam, ROBOT, cond, Cost({"ise": 1.0}, joint_weights=w), n_trials=300,
               batch_size=12, sampler="cmaes", seed=0)  # fmt: skip
    Kv = res.best_params["Kv"]
    np.testing.assert_allclose(Kv, np.sqrt(Kp), rtol=0.01)
    closed = (w * e0**2 * (Kv**2 + Kp) / (2 * Kp * Kv)).sum()
    assert res.best_value == pytest.approx(closed, rel=1e-5)
    np.testing.assert_array_equal(res.best_params["Kp"], Kp)  # the fixed part


@pytest.mark.parametrize("sampler", ["tpe", "cmaes"])
def test_same_seed_same_result_and_executor_does_not_change_it(sampler):
    cond = _exact_step(np.deg2rad([3.0, -3.0, 3.0]), t_final=0.3, dt=2e-3)
    fam = FixedGains(Kv=Param(5.0, 80.0, log=True), Kp=Param(50.0, 2000.0, log=True))
    kw = dict(n_trials=16, batch_size=8, sampler=sampler, seed=3)
    a = tune(fam, ROBOT, cond, **kw)
    b = tune(fam, ROBOT, cond, **kw)
    with ThreadPoolExecutor(2) as ex:
        c = tune(fam, ROBOT, cond, executor=ex, chunk_size=3, **kw)
        c1 = tune(fam, ROBOT, cond, executor=ex, chunk_size=1, **kw)  # lone one-row batches
    for other in (b, c, c1):
        assert [t["value"] for t in a.trials] == [t["value"] for t in other.trials]
        for ta, tb in zip(a.trials, other.trials, strict=True):
            for k in ta["params"]:
                np.testing.assert_array_equal(ta["params"][k], tb["params"][k])
    d = tune(fam, ROBOT, cond, **{**kw, "seed": 4})
    assert [t["value"] for t in a.trials] != [t["value"] for t in d.trials]
    # the best is the smallest value of the history
    assert a.best_value == min(t["value"] for t in a.trials)


def test_constraints_hold_for_the_winner_on_held_out_conditions():
    # ISE alone wants the largest gains; a peak-torque limit caps them
    cond = _exact_step(np.deg2rad([3.0, 3.0, 3.0]), t_final=0.4, dt=1e-3)
    held = _exact_step(np.deg2rad([3.0, 3.0, 3.0]), t_final=0.8, dt=1e-3)
    limit = np.array([30.0, 60.0, 10.0])
    fam = FixedGains(Kp=Param(50.0, 5000.0, log=True), Kv=Param(5.0, 150.0, log=True))
    cost = Cost({"ise": 1.0}, peak_torque=limit)
    res = tune(fam, ROBOT, cond, cost, n_trials=32, batch_size=16, seed=1, held_out=held)
    assert res.feasible
    assert any(not t["feasible"] for t in res.trials)  # the limit binds
    ho = res.held_out
    assert ho.feasible and ho.violation <= 0
    # recompute the winner's peak torque from a logged simulation
    Kp, Kv = res.best_params["Kp"], res.best_params["Kv"]
    sim = pf.simulate(ROBOT, pf.classical_ctc(ROBOT, Kp=Kp, Kv=Kv), HOLD, 0.8, 1e-3,
                      q0=held.q0[0])  # fmt: skip
    peak = np.abs(sim.tau).max(axis=0)
    assert (peak <= limit).all()
    np.testing.assert_allclose(ho.per_joint["peak_torque"][0], peak, rtol=1e-12)


def test_term_values_agree_with_the_logged_signals():
    noise = pf.MeasurementNoise(std_q=np.deg2rad(0.01), std_v=np.deg2rad(0.5), seed=2)
    cond = Conditions.make(ROBOT, t_final=0.5, dt=1e-3, noise=noise)
    ctrl = pf.classical_ctc(ROBOT)
    sim = pf.simulate(ROBOT, ctrl, cond.trajectory, 0.5, 1e-3, q0=cond.q0[1],
                      noise=noise.for_plant(1))  # fmt: skip
    e = sim.q_d - sim.q
    T = 0.5
    ise = np.trapezoid(e**2, sim.t, axis=0)
    tv = np.abs(np.diff(sim.tau, axis=0)).sum(axis=0) / T
    out = evaluate_candidates(
        FixedGains(Kp=Param(299.0, 301.0), Kv=35.0), ROBOT, {"Kp": np.full((1, 3), 300.0)},
        cond, Cost({"ise": 1.0, "noise_torque": 1.0}),
    )  # fmt: skip
    pj = out["per_joint"]
    np.testing.assert_allclose(pj["ise"][0, 1], ise, rtol=1e-9)
    np.testing.assert_allclose(pj["variation_rate"][0, 1], tv, rtol=1e-9)
    np.testing.assert_allclose(pj["peak_torque"][0, 1], np.abs(sim.tau).max(axis=0), rtol=1e-12)
    # noise torque: rms(tau)^2 - rms(tau_ideal)^2, the ideal run without noise
    ideal = pf.simulate(ROBOT, ctrl, cond.trajectory, 0.5, 1e-3, q0=cond.q0[1])
    rms = lambda x: np.sqrt(np.trapezoid(x**2, sim.t, axis=0) / T)  # noqa: E731
    expect = np.sqrt(np.maximum(rms(sim.tau) ** 2 - rms(ideal.tau) ** 2, 0))
    np.testing.assert_allclose(pj["noise_torque"][0, 1], expect, rtol=1e-6)
    assert (pj["noise_torque"] > 0).all()
    # terms from plain metrics without an ideal run: no noise torque
    ones = np.ones((1, 3))
    metrics = {"rms_error": ones, "iae": ones, "rms_torque": ones, "peak_torque": ones,
               "torque_variation": 2 * ones, "settling_time": np.full((1, 3), np.inf)}  # fmt: skip
    t0 = term_values(metrics, 2.0, None)
    assert (t0["noise_torque"] == 0).all() and (t0["settling_time"] == 2.0).all()
    assert (t0["variation_rate"] == 1.0).all() and (t0["ise"] == 2.0).all()


def _study_settings(**kw):
    from puma_fuzzy.studies.study import StudySettings

    return StudySettings(**kw)


def _random_errors(B, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(0, 0.1, (B, 3)), rng.normal(0, 1.0, (B, 3))


def test_ramp_scheduler_matches_its_formula_and_rows_match_alone():
    B = 5
    rng = np.random.default_rng(1)
    P = {
        "G1": rng.uniform(2, 50, (B, 3)), "G2": rng.uniform(0.5, 5, (B, 3)),
        "Kp_min": rng.uniform(100, 300, (B, 3)), "Kv_min": rng.uniform(10, 30, (B, 3)),
    }  # fmt: skip
    P["Kp_max"] = P["Kp_min"] * 3
    P["Kv_max"] = P["Kv_min"] * 2
    s = RampScheduler(3, **P)
    e, ed = _random_errors(B)
    Kp, Kv = s.gains(e, ed)
    for b in range(B):
        for j in range(3):
            r = min(1.0, P["G1"][b, j] * abs(e[b, j]))
            assert Kp[b, j] == pytest.approx(P["Kp_min"][b, j] + 2 * P["Kp_min"][b, j] * r)
        alone = RampScheduler(3, **{k: v[b] for k, v in P.items()})
        np.testing.assert_array_equal(alone.gains(e[b], ed[b])[1], Kv[b])
        np.testing.assert_array_equal(
            s.rows(b, b + 1).gains(e[b : b + 1], ed[b : b + 1])[0], Kp[b : b + 1]
        )
    with pytest.raises(ConfigurationError, match="Kp_min must be <= Kp_max"):
        RampScheduler(3, Kp_min=500.0, Kp_max=400.0)


@pytest.mark.parametrize("family", [RampFamily(), FuzzyFamily()], ids=["ramp", "fuzzy"])
def test_family_rows_give_the_gains_of_each_candidate_alone(family):
    B = 6
    rng = np.random.default_rng(2)
    params = {}
    for name, p in family.space.items():
        lo, hi = (np.log(p.low), np.log(p.high)) if p.log else (p.low, p.high)
        x = rng.uniform(lo, hi, (B, 1))
        x = np.exp(x) if p.log else x
        if p.step:
            x = p.low + np.round((x - p.low) / p.step) * p.step
        params[name] = np.repeat(x, 3, axis=1)
    if "peak" in params:  # two runs of equal peaks: a stacked controller of two blocks
        params["peak"][:3], params["peak"][3:] = 0.3, 0.6
    ctrl = family.build(ROBOT, params)
    q = rng.normal(0, 0.2, (B, 3))
    v = rng.normal(0, 1.0, (B, 3))
    z = np.zeros((B, 3))
    tau, Kp, Kv = ctrl.evaluate(0.0, q, v, z, z, z)
    for b in range(B):
        one = family.build(ROBOT, {k: x[b : b + 1] for k, x in params.items()})
        tb, kpb, kvb = one.evaluate(0.0, q[b], v[b], z[b], z[b], z[b])
        np.testing.assert_array_equal(tb, tau[b])
        np.testing.assert_array_equal(kpb, Kp[b])
        np.testing.assert_array_equal(kvb, Kv[b])


def test_fuzzy_family_with_the_paper_shape_is_the_paper_scheduler():
    fam = FuzzyFamily()
    P = {"Kp_min": 300.0, "Kp_ratio": 4.0, "Kv_min": 35.0, "Kv_ratio": 2.0,
         "G1": 1 / np.deg2rad(10), "G2": 1 / np.deg2rad(60), "peak": 0.5}  # fmt: skip
    ctrl = fam.build(ROBOT, {k: np.full((1, 3), v) for k, v in P.items()})
    ref = pf.fuzzy_ctc(ROBOT)
    q, v = np.deg2rad([[2.0, -7.0, 15.0]]), np.deg2rad([[30.0, -5.0, 80.0]])
    z = np.zeros((1, 3))
    np.testing.assert_array_equal(
        ctrl.evaluate(0, q, v, z, z, z)[0], ref.evaluate(0, q, v, z, z, z)[0]
    )


def test_stacked_controller_runs_blocks_and_slices():
    a = pf.classical_ctc(ROBOT)
    b = pf.fuzzy_ctc(ROBOT)
    s = StackedController([a, b], sizes=[2, 3])
    q, v = _random_errors(5, 4)
    z = np.zeros((5, 3))
    tau, Kp, _ = s.evaluate(0.0, q, v, z, z, z)
    np.testing.assert_array_equal(tau[:2], a.evaluate(0.0, q[:2], v[:2], z[:2], z[:2], z[:2])[0])
    np.testing.assert_array_equal(tau[2:], b.evaluate(0.0, q[2:], v[2:], z[2:], z[2:], z[2:])[0])
    assert (Kp[:2] == pf.control.controllers.PAPER_KP).all()
    np.testing.assert_array_equal(Kp[2:], b.evaluate(0.0, q[2:], v[2:], z[2:], z[2:], z[2:])[1])
    cut = s.rows(1, 4)
    assert cut.sizes == (1, 2)
    np.testing.assert_array_equal(
        cut.evaluate(0.0, q[1:4], v[1:4], z[1:4], z[1:4], z[1:4])[0], tau[1:4]
    )
    # in a batch: rows equal the simulations of each controller alone (2 workers split the blocks)
    plants = [ROBOT] * 5
    res = pf.simulate_batch(
        plants, s, pf.PaperTrajectory(), 0.2, 1e-3, workers=2, convention="local"
    )
    alone = pf.simulate(ROBOT, b, pf.PaperTrajectory(), 0.2, 1e-3)
    np.testing.assert_allclose(res.q[:, 3], alone.q, rtol=0, atol=1e-15)
    plain = pf.simulate(ROBOT, a, pf.PaperTrajectory(), 0.2, 1e-3)
    np.testing.assert_allclose(res.q[:, 0], plain.q, rtol=0, atol=1e-15)
    with pytest.raises(ConfigurationError, match="needs a whole number of rows"):
        StackedController([a, b])


def test_paired_comparison_is_the_mean_difference_with_an_interval():
    cond = Conditions.make(
        ROBOT, uncertainty=pf.PlantUncertainty(mass_scale=pf.Uniform(0.8, 1.2)), n_plants=4,
        t_final=0.3, dt=1e-3, seed=5,
    )  # fmt: skip
    fam = FixedGains(Kp=Param(1, 2), Kv=Param(1, 2))
    cost = Cost({"ise": 1.0})
    hi = evaluate(fam, ROBOT, {"Kp": 900.0, "Kv": 60.0}, cond, cost)
    lo = evaluate(fam, ROBOT, {"Kp": 300.0, "Kv": 35.0}, cond, cost)
    assert hi.cost.shape == (8,)
    p = hi.paired(lo)
    d = hi.cost - lo.cost
    assert p["mean"] == pytest.approx(d.mean())
    assert p["low"] <= p["mean"] <= p["high"] and p["high"] < 0  # higher gains: less ISE
    assert p["relative"] == pytest.approx(d.mean() / lo.cost.mean())
    same = lo.paired(lo)
    assert same["mean"] == same["low"] == same["high"] == 0.0
    with pytest.raises(ConfigurationError, match="term must be 'cost' or one of"):
        lo.paired(hi, "isee")


def test_front_is_the_nondominated_feasible_set():
    cond = _exact_step(np.deg2rad([3.0, 3.0, 3.0]), t_final=0.3, dt=2e-3)
    fam = FixedGains(Kp=Param(50.0, 3000.0, log=True), Kv=Param(5.0, 100.0, log=True))
    res = tune(fam, ROBOT, cond, Cost({"ise": 1.0, "variation_rate": 1e-3}), n_trials=16,
               batch_size=16, sampler="random", seed=0)  # fmt: skip
    with pytest.raises(ConfigurationError, match="front terms must be among"):
        res.front("ise", "smoothness")
    front = res.front("ise", "variation_rate")
    pts = [(t["terms"]["ise"], t["terms"]["variation_rate"]) for t in res.trials if t["feasible"]]
    for t in front:
        x, y = t["terms"]["ise"], t["terms"]["variation_rate"]
        assert not any(a <= x and b <= y and (a, b) != (x, y) for a, b in pts)
    dominated = [
        p
        for p in pts
        if p not in [(t["terms"]["ise"], t["terms"]["variation_rate"]) for t in front]
    ]
    for a, b in dominated:
        assert any(
            x <= a and y <= b
            for x, y in [(t["terms"]["ise"], t["terms"]["variation_rate"]) for t in front]
        )


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: Cost({"isee": 1.0}), "unknown cost terms"),
        (lambda: Cost({}), "at least one term"),
        (lambda: Cost({"ise": -1.0}), "finite number >= 0"),
        (lambda: Param(2.0, 1.0), "low < high"),
        (lambda: Param(0.0, 1.0, log=True), "log-scale Param needs low > 0"),
        (lambda: FixedGains(Kp="a lot"), "must be a Param"),
        (lambda: RampFamily(peak=Param(0.1, 0.9)), "has no parameter"),
        (lambda: FuzzyFamily(peak=Param(0.1, 0.9, per_joint=True)), "one value for all joints"),
        (
            lambda: tune(FixedGains(Kp=300.0, Kv=35.0), ROBOT, _exact_step(np.full(3, 0.01))),
            "nothing to tune",
        ),
        (
            lambda: tune(FixedGains(), ROBOT, _exact_step(np.full(3, 0.01)), sampler="grid"),
            "sampler must be",
        ),
        (lambda: tune(FixedGains(), ROBOT, "paper"), "conditions must be Conditions"),
        (lambda: tune(FixedGains(), ROBOT, _exact_step(np.full(3, 0.01)), n_trials=0), "n_trials"),
        (lambda: Conditions.make(ROBOT, errors=np.zeros((2, 4))), "errors must be"),
        (lambda: Conditions.make(UR5), "default reference is the paper's 3-joint"),
        (lambda: _study_settings(lambdas=()), "lambdas must be"),
        (lambda: _study_settings(samplers=("grid",)), "samplers must be"),
        (lambda: _study_settings(n_trials=0), "n_trials must be"),
        (lambda: Conditions.make(UR5, trajectory=pf.PaperTrajectory()), "has 3 joints but"),
        (lambda: Conditions.make(ROBOT, q0=np.zeros(3)), "set by the tuner"),
        (lambda: Conditions.make(ROBOT, sensor="encoder"), "sensor must be a puma_fuzzy.Sensor"),
        (
            lambda: evaluate(
                FixedGains(Kp=np.ones(4)), ROBOT, {"Kv": 1.0}, _exact_step(np.full(3, 0.01)), Cost()
            ),
            "4 values",
        ),
    ],
)
def test_bad_settings_are_refused_with_the_fix(make, match):
    with pytest.raises(ConfigurationError, match=match):
        make()


def test_stacked_scheduler_gains_by_block_and_in_a_split_batch():
    from puma_fuzzy.control.stacked import StackedScheduler

    ramp = RampScheduler(3, Kp_min=np.array([[100.0] * 3, [200.0] * 3]), Kp_max=900.0)
    paper = pf.paper_scheduler(3)
    s = StackedScheduler([ramp, paper], sizes=[2, 3])
    e, ed = _random_errors(5, 6)
    Kp, Kv = s.gains(e, ed)
    np.testing.assert_array_equal(Kp[:2], ramp.gains(e[:2], ed[:2])[0])
    np.testing.assert_array_equal(Kv[2:], paper.gains(e[2:], ed[2:])[1])
    cut = s.rows(1, 4)
    assert cut.sizes == (1, 2)
    np.testing.assert_array_equal(cut.gains(e[1:4], ed[1:4])[0], Kp[1:4])
    ctrl = pf.ComputedTorqueController(ROBOT, scheduler=s)
    res = pf.simulate_batch([ROBOT] * 5, ctrl, pf.PaperTrajectory(), 0.2, 1e-3, workers=2)
    alone = pf.simulate(ROBOT, pf.fuzzy_ctc(ROBOT), pf.PaperTrajectory(), 0.2, 1e-3)
    np.testing.assert_allclose(res.q[:, 4], alone.q, rtol=0, atol=1e-15)
    first = pf.simulate(ROBOT, pf.ComputedTorqueController(ROBOT, scheduler=ramp.rows(0, 1)),
                        pf.PaperTrajectory(), 0.2, 1e-3)  # fmt: skip
    np.testing.assert_allclose(res.q[:, 0], first.q, rtol=0, atol=1e-15)
    with pytest.raises(ConfigurationError, match="carries parameters for 2 rows, not 3"):
        StackedScheduler([ramp, paper], sizes=[3, 3])


def test_tune_runs_on_another_robot():
    n = UR5.nv
    ref = pf.QuinticTrajectory(np.zeros(n), np.full(n, 0.2), 0.2)
    cond = Conditions.make(UR5, trajectory=ref, t_final=0.2, dt=1e-3)
    res = tune(FixedGains(), UR5, cond, n_trials=4, batch_size=4, sampler="random", seed=0)
    assert res.best_params["Kp"].shape == (n,) and len(res.trials) == 4
    again = evaluate(FixedGains(), UR5, res.best_params, cond, Cost())
    assert again.cost.mean() == pytest.approx(res.best_value, rel=1e-12)


def test_concatenated_evaluations_are_one_evaluation_of_all_conditions():
    a_cond = Conditions.make(ROBOT, t_final=0.2, dt=1e-3, label="a")
    ref = pf.QuinticTrajectory(np.zeros(3), np.full(3, 0.1), 0.2)
    b_cond = Conditions.make(ROBOT, trajectory=ref, t_final=0.2, dt=1e-3, label="b")
    p = {"Kp": 300.0, "Kv": 35.0}
    a, b = (evaluate(FixedGains(), ROBOT, p, c, Cost()) for c in (a_cond, b_cond))
    ab = Evaluation.concat([a, b])
    np.testing.assert_array_equal(ab.cost, np.concatenate([a.cost, b.cost]))
    for k in a.terms:
        np.testing.assert_array_equal(ab.terms[k], np.concatenate([a.terms[k], b.terms[k]]))
    assert ab.label == "a + b" and ab.feasible and ab.violation == max(a.violation, b.violation)
    # paired against itself shifted: the mean difference of all conditions
    assert ab.paired(Evaluation.concat([a, a]))["mean"] == pytest.approx(
        (b.cost - a.cost).mean() / 2
    )
    with pytest.raises(ConfigurationError, match="concat needs at least one Evaluation"):
        Evaluation.concat([])
