import csv
import dataclasses
import json

import numpy as np
import pytest

from puma_fuzzy.control.scheduler import paper_scheduler
from puma_fuzzy.errors import ConfigurationError
from puma_fuzzy.sim.scenarios import SCENARIOS
from puma_fuzzy.studies.compare import compare, make_controller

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


def test_equal_peak_baseline_has_no_more_peak_torque(short_cmp):
    for name in ("paper", "mass"):
        fz = short_cmp.row(name, "fuzzy").metrics.peak_torque
        eq = short_cmp.row(name, "ctc_equal_peak").metrics.peak_torque
        ratio = (eq / fz).max()
        assert 0.99 <= ratio <= 1.0 + 1e-12
        s = short_cmp.equal_peak[name]
        res = short_cmp.results[(name, "ctc_equal_peak")]
        np.testing.assert_allclose(res.Kp[0], 300 * s * s)
        np.testing.assert_allclose(res.Kv[0], 35 * s)
    # in the paper scenario, fixed gains at the fuzzy peak torque settle sooner on every joint
    p_eq = short_cmp.row("paper", "ctc_equal_peak").metrics
    p_fz = short_cmp.row("paper", "fuzzy").metrics
    assert (p_eq.settling_time <= p_fz.settling_time).all()
    # ... but the fuzzy CTC, front-loading its gain, has the lower RMS error: a mixed picture
    assert (p_fz.rms_error < p_eq.rms_error).all()
    assert "picture is mixed" in short_cmp.verdicts()[0]


def test_rows_files_and_table(short_cmp, tmp_path):
    assert len(short_cmp.rows) == 2 * 5
    doc = json.loads(short_cmp.to_json(tmp_path / "m.json").read_text())
    assert len(doc["rows"]) == 10 and set(doc["equal_peak_scale"]) == {"paper", "mass"}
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
