import csv
import dataclasses
import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from puma_fuzzy.control.scheduler import paper_scheduler
from puma_fuzzy.errors import ConfigurationError
from puma_fuzzy.sim.scenarios import SCENARIOS
from puma_fuzzy.studies.compare import (
    compare,
    equal_peak_gains,
    equal_peak_scale,
    make_controller,
)

BAND = np.deg2rad(0.1)


@pytest.fixture(scope="module")
def paper_cmp(puma):
    """The real paper scenario (10 s): classical, fuzzy and max-gain CTC."""
    return compare(["paper"], ["ctc", "fuzzy", "ctc_max"], model=puma, equal_peak=False)


@pytest.fixture(scope="module")
def short_cmp(puma):
    """2-s variants of paper and mass, all controllers, with the equal-peak baseline."""
    scs = [dataclasses.replace(SCENARIOS[n], t_final=2.0) for n in ("paper", "mass")]
    return compare(scs, model=puma, equal_peak=True)


def _analytic_settling(e0, ed0, kp=300.0, kv=35.0, band=BAND):
    """Last time |e(t)| > band for e'' + kv e' + kp e = 0 (roots -15, -20), on a fine grid."""
    l1, l2 = np.roots([1.0, kv, kp])
    t = np.linspace(0, 2, 2_000_001)
    c2 = (ed0 - l1 * e0) / (l2 - l1)
    e = (e0 - c2) * np.exp(l1 * t) + c2 * np.exp(l2 * t)
    return t[np.flatnonzero(np.abs(e) > band)[-1] + 1]


def test_classical_settling_matches_the_analytic_error_dynamics(paper_cmp, puma):
    e0, ed0 = np.deg2rad([3, 6, 9]), np.deg2rad([18, 8, 5])
    expected = [_analytic_settling(a, b) for a, b in zip(e0, ed0, strict=True)]
    rk4 = dataclasses.replace(SCENARIOS["paper"], integrator="rk4", t_final=2.0)
    ts_rk4 = compare([rk4], ["ctc"], model=puma, equal_peak=False).row("paper", "ctc")
    np.testing.assert_allclose(ts_rk4.metrics.settling_time, expected, atol=1e-5)
    # semi-implicit Euler at 1 ms: its discrete poles are ~1 % slower than -15, -20
    ts = paper_cmp.row("paper", "ctc").metrics.settling_time
    np.testing.assert_allclose(ts, expected, rtol=0.02)


def test_paper_claim_fuzzy_settles_sooner_than_classical(paper_cmp):
    """The paper's claim holds in our reading: fuzzy CTC enters the band sooner on each joint."""
    fz = paper_cmp.row("paper", "fuzzy").metrics
    ct = paper_cmp.row("paper", "ctc").metrics
    assert (fz.settling_time < ct.settling_time).all()
    assert (fz.rms_error < ct.rms_error).all()


def test_but_the_fuzzy_gains_are_higher_and_fixed_high_gains_do_better(paper_cmp):
    res = paper_cmp.results[("paper", "fuzzy")]
    assert (res.Kp >= 300.0 - 1e-9).all() and (res.Kv >= 35.0 - 1e-9).all()
    assert res.Kp.max() > 600.0  # the scheduler really raised the gain during the transient
    fz = paper_cmp.row("paper", "fuzzy").metrics
    mx_row = paper_cmp.row("paper", "ctc_max")
    assert mx_row.kp_range == (1200.0, 1200.0) and mx_row.kv_range == (70.0, 70.0)
    assert (mx_row.metrics.settling_time <= fz.settling_time).all()
    verdict = paper_cmp.verdicts()[0]
    assert "ONLY THROUGH HIGHER GAINS" in verdict and "NOT smoother" in verdict


def _peak(res):
    return np.abs(res.tau).max(axis=0)


def _rms(res):
    e = res.q_d - res.q  # rad, on the uniform grid
    return np.sqrt(np.mean(e**2, axis=0))


def _settled(res, band=BAND):
    out = np.abs(res.q_d - res.q) > band
    return np.array([res.t[np.flatnonzero(col)[-1] + 1] for col in out.T])


def test_equal_peak_baseline_matches_the_fuzzy_peak_on_every_joint(short_cmp):
    for name in ("paper", "mass"):
        fit = short_cmp.equal_peak[name]
        res = short_cmp.results[(name, "ctc_equal_peak")]
        target = _peak(short_cmp.results[(name, "fuzzy")])
        assert fit.matched and fit.message == ""
        # recomputed from the logged torques: every joint within 0.1 %, not only one
        np.testing.assert_allclose(_peak(res), target, rtol=1e-3)
        np.testing.assert_allclose(fit.peak, _peak(res), rtol=0, atol=0)
        # classical damping ratio per joint: Kp_j = 300 s_j^2, Kv_j = 35 s_j
        assert fit.scale.shape == (3,) and len(set(np.round(fit.scale, 3))) == 3
        np.testing.assert_allclose(res.Kp[0], 300 * fit.scale**2)
        np.testing.assert_allclose(res.Kv[0], 35 * fit.scale)
        np.testing.assert_allclose(res.Kv[0] ** 2 / (4 * res.Kp[0]), 35**2 / 1200)
    # in the paper scenario, fixed gains at the fuzzy peak torque settle sooner AND have the
    # lower RMS error on every joint (independent numpy recomputation from the logs)
    eq, fz = short_cmp.results[("paper", "ctc_equal_peak")], short_cmp.results[("paper", "fuzzy")]
    assert (_settled(eq) < _settled(fz)).all()
    assert (_rms(eq) < _rms(fz)).all()
    np.testing.assert_allclose(
        short_cmp.row("paper", "ctc_equal_peak").metrics.rms_error, _rms(eq), rtol=1e-2
    )  # the metric integrates in time; the plain mean of the samples agrees to ~0.6 %
    verdict = short_cmp.verdicts()[0]
    assert "at equal peak torque a fixed-gain CTC does at least as well on every joint" in verdict
    assert "picture is mixed" not in verdict


def test_equal_peak_not_reachable_is_reported_not_claimed(puma):
    """A target below what the lowest scale gives: 'not matched', never a silent bound."""
    sc = dataclasses.replace(SCENARIOS["paper"], t_final=0.3, transient=0.2)
    plant = sc.plant(puma)
    classical = _peak(sc.run(make_controller("ctc", puma, sc), plant))
    target = classical * np.array([1.0, 0.05, 1.0])  # joint 2: far below even s = 0.5
    fit, res = equal_peak_gains(sc, puma, plant, target, lo=0.5, hi=2.0, iterations=12)
    assert not fit.matched
    assert fit.scale[1] == pytest.approx(0.5)  # pinned at the lower bound
    assert _peak(res)[1] > 2 * target[1]  # really out of reach, recomputed from the log
    assert "joint 2" in fit.message and "(a bound)" in fit.message
    assert "NOT matched" in res.meta["controller"]
    with pytest.raises(ConfigurationError, match=r"peak torque not matched to 0.001.*joint 2"):
        equal_peak_scale(sc, puma, plant, target, lo=0.5, hi=2.0, iterations=12)


def test_unmatched_baseline_is_left_out_of_the_verdict(short_cmp):
    bad = dataclasses.replace(short_cmp.equal_peak["paper"], matched=False, message="test: off")
    cmp = dataclasses.replace(short_cmp, equal_peak={**short_cmp.equal_peak, "paper": bad})
    verdict = cmp.verdicts()[0]
    assert "No equal-peak baseline: test: off; it is left out of the verdict" in verdict
    assert "at equal peak torque" not in verdict


def test_compare_on_an_executor_gives_the_same_numbers(puma):
    sc = dataclasses.replace(SCENARIOS["paper"], t_final=0.5, transient=0.4)
    here = compare([sc], ["ctc", "fuzzy"], model=puma, progress_bar=False)
    with ThreadPoolExecutor(max_workers=2) as ex:
        there = compare([sc], ["ctc", "fuzzy"], model=puma, progress_bar=False, executor=ex)
        chunked = compare([sc], ["ctc", "fuzzy", "pd_g"], model=puma, progress_bar=False,
                          executor=ex, chunk_size=2, equal_peak=False)  # fmt: skip
    assert [(r.scenario, r.controller) for r in there.rows] == [
        (r.scenario, r.controller) for r in here.rows
    ]
    for key, res in here.results.items():
        np.testing.assert_array_equal(there.results[key].tau, res.tau)
        np.testing.assert_array_equal(there.results[key].q, res.q)
        if key[1] != "ctc_equal_peak":
            np.testing.assert_array_equal(chunked.results[key].q, res.q)
    assert [r.controller for r in chunked.rows] == ["ctc", "fuzzy", "pd_g"]
    np.testing.assert_array_equal(there.equal_peak["paper"].scale, here.equal_peak["paper"].scale)
    assert there.verdicts() == here.verdicts()


def test_rows_files_and_table(short_cmp, tmp_path):
    assert len(short_cmp.rows) == 2 * 5
    doc = json.loads(short_cmp.to_json(tmp_path / "m.json").read_text())
    assert len(doc["rows"]) == 10 and set(doc["equal_peak_scale"]) == {"paper", "mass"}
    fit = short_cmp.equal_peak["mass"]
    assert doc["equal_peak_scale"]["mass"] == fit.scale.tolist()
    assert doc["equal_peak"]["mass"]["matched"] is True
    np.testing.assert_allclose(doc["equal_peak"]["mass"]["Kp"], 300 * fit.scale**2)
    assert doc["rows"][1]["controller"] == "fuzzy"
    np.testing.assert_allclose(
        doc["rows"][1]["settling_time"], short_cmp.row("paper", "fuzzy").metrics.settling_time
    )
    rows = list(csv.DictReader(short_cmp.to_csv(tmp_path / "m.csv").open()))
    assert len(rows) == 10 * 3
    r = next(
        x
        for x in rows
        if x["scenario"] == "mass" and x["controller"] == "pd_g" and x["joint"] == "2"
    )
    assert float(r["peak_torque_Nm"]) == short_cmp.row("mass", "pd_g").metrics.peak_torque[1]
    table = short_cmp.table()
    assert "CTC at fuzzy max gains" in table and "never" in table  # mass: joints 2, 3 never settle


def test_unknown_names(puma):
    with pytest.raises(
        ConfigurationError, match=r"unknown controller 'lqr'; expected one of \['ctc'"
    ):
        compare(["paper"], ["lqr"], model=puma)
    with pytest.raises(ConfigurationError, match="unknown controller 'mpc'"):
        make_controller("mpc", puma, SCENARIOS["paper"])
    with pytest.raises(ConfigurationError, match="unknown scenario 'moon'"):
        compare(["moon"], model=puma)


def test_scheduler_is_shared_and_injectable(puma):
    sched = paper_scheduler(3, Kp_max=600.0, Kv_max=50.0)
    ctrl = make_controller("ctc_max", puma, SCENARIOS["paper"], sched)
    np.testing.assert_array_equal(ctrl.Kp, [600.0] * 3)
    np.testing.assert_array_equal(ctrl.Kv, [50.0] * 3)
