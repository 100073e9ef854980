"""Monte Carlo: seeded distributions, reproducibility, support checks, summaries and plots."""

from __future__ import annotations

import math

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.control.controllers import fuzzy_ctc
from puma_fuzzy.errors import ConfigurationError, InputError
from puma_fuzzy.results.batch_result import METRIC_NAMES
from puma_fuzzy.studies.monte_carlo import monte_carlo
from puma_fuzzy.studies.uncertainty import (
    Fixed,
    LogNormal,
    Normal,
    PlantUncertainty,
    TruncatedNormal,
    Uniform,
)

T_FINAL, DT, TRANSIENT = 0.5, 1e-3, 0.25
UNC = PlantUncertainty(
    mass_scale=Uniform(0.7, 1.3),
    inertia_scale=(LogNormal(1.0, 0.2), Uniform(0.8, 1.2), Fixed(1.0)),
    friction_scale=TruncatedNormal(1.0, 0.3, 0.5, 1.5),
    payload_mass=Uniform(0.0, 2.0),
)


def _mc(puma, seed, n=12, **kw):
    return monte_carlo(
        puma,
        fuzzy_ctc(puma),
        "paper",
        T_FINAL,
        DT,
        UNC,
        n,
        seed,
        transient=TRANSIENT,
        progress=False,
        workers=1,
        **kw,
    )


# ---------------------------------------------------------------------------- distributions
@pytest.mark.parametrize(
    ("dist", "mean", "var"),
    [
        (Uniform(0.5, 1.5), 1.0, 1.0 / 12.0),
        (Normal(2.0, 0.5), 2.0, 0.25),
        (LogNormal(1.0, 0.25), math.exp(0.25**2 / 2), (math.exp(0.25**2) - 1) * math.exp(0.25**2)),
    ],
)
def test_distribution_moments(dist, mean, var):
    x = dist.sample(np.random.default_rng(0), 200_000)
    # 5 standard errors of the sample mean / variance
    assert abs(x.mean() - mean) < 5 * math.sqrt(var / x.size)
    assert abs(x.var() - var) < 0.02 * var
    lo, hi = dist.support
    assert (x >= lo).all() and (x <= hi).all()


def test_truncated_normal_matches_the_analytic_mean():
    d = TruncatedNormal(1.0, 0.5, 0.8, 2.0)
    x = d.sample(np.random.default_rng(1), 200_000)
    assert x.min() >= 0.8 and x.max() <= 2.0
    a, b = (0.8 - 1.0) / 0.5, (2.0 - 1.0) / 0.5
    phi = lambda z: math.exp(-z * z / 2) / math.sqrt(2 * math.pi)  # noqa: E731
    Phi = lambda z: 0.5 * (1 + math.erf(z / math.sqrt(2)))  # noqa: E731
    mean = 1.0 + 0.5 * (phi(a) - phi(b)) / (Phi(b) - Phi(a))
    assert abs(x.mean() - mean) < 3e-3


def test_distributions_reject_bad_parameters():
    with pytest.raises(ConfigurationError, match="low < high"):
        Uniform(1.0, 1.0)
    with pytest.raises(ConfigurationError, match="std must be > 0"):
        Normal(1.0, 0.0)
    with pytest.raises(ConfigurationError, match="median > 0"):
        LogNormal(-1.0, 0.1)
    with pytest.raises(ConfigurationError, match="keeps only"):
        TruncatedNormal(0.0, 0.01, 5.0, 6.0)
    with pytest.raises(ConfigurationError, match="must be finite"):
        Uniform(0.0, math.inf)


# ---------------------------------------------------------------------------- support checks
def test_negative_masses_are_refused():
    with pytest.raises(ConfigurationError, match="negative masses"):
        PlantUncertainty(mass_scale=Normal(1.0, 0.1))
    with pytest.raises(ConfigurationError, match=r"mass_scale\[1\].*negative masses"):
        PlantUncertainty(mass_scale=(Uniform(0.9, 1.1), Uniform(-0.5, 2.0), Fixed(1.0)))
    with pytest.raises(ConfigurationError, match="negative payload mass"):
        PlantUncertainty(payload_mass=Normal(1.0, 0.5))
    with pytest.raises(ConfigurationError, match="zero or negative friction"):
        PlantUncertainty(friction_scale=Uniform(0.0, 1.0))
    with pytest.raises(ConfigurationError, match="inertia values"):
        PlantUncertainty(inertia_scale=Fixed(-1.0))
    with pytest.raises(ConfigurationError, match="must be a distribution"):
        PlantUncertainty(mass_scale="big")


def test_wrong_number_of_per_body_distributions(puma):
    u = PlantUncertainty(mass_scale=(Uniform(0.9, 1.1), Uniform(0.9, 1.1)))
    with pytest.raises(ConfigurationError, match="expected 1 or 3"):
        u.sample(4, 0, n_bodies=3, n_joints=3)
    with pytest.raises(ConfigurationError, match="n_plants must be >= 1"):
        UNC.sample(0, 0, n_bodies=3, n_joints=3)
    with pytest.raises(ConfigurationError, match="must be a PlantUncertainty"):
        monte_carlo(puma, fuzzy_ctc(puma), "paper", T_FINAL, DT, {"mass_scale": 1.1}, 3, 0)


def test_table_is_applied_to_the_plants(puma):
    table = UNC.sample(5, 3, n_bodies=3, n_joints=3)
    plants = UNC.plants(puma, table)
    for i, p in enumerate(plants):
        for j in (1, 2):  # bodies before the end effector: mass scaled exactly
            assert math.isclose(
                p.model.inertias[j].mass, table.mass_scale[i, j - 1] * puma.model.inertias[j].mass
            )
            np.testing.assert_allclose(
                p.model.inertias[j].inertia,
                table.inertia_scale[i, j - 1] * puma.model.inertias[j].inertia,
                rtol=1e-15,
            )
        np.testing.assert_allclose(
            p.viscous_friction, table.friction_scale[i] * puma.viscous_friction
        )
        # the payload adds to the last body
        assert math.isclose(
            p.total_mass() if callable(p.total_mass) else p.total_mass,
            sum(table.mass_scale[i, j] * puma.model.inertias[j + 1].mass for j in range(3))
            + table.payload_mass[i],
        )
    assert (table.inertia_scale[:, 2] == 1.0).all()
    assert (table.friction_scale >= 0.5).all() and (table.friction_scale <= 1.5).all()


# ---------------------------------------------------------------------------- reproducibility
def test_same_seed_same_result_different_seed_differs(puma):
    a, b, c = _mc(puma, 11), _mc(puma, 11), _mc(puma, 12)
    for name, col in a.table.as_dict().items():
        np.testing.assert_array_equal(col, b.table.as_dict()[name])
        assert not np.array_equal(col, c.table.as_dict()[name]) or name == "inertia_scale"
    for name in METRIC_NAMES:
        np.testing.assert_array_equal(a.metrics[name], b.metrics[name])
    assert not np.array_equal(a.metrics["rms_error"], c.metrics["rms_error"])
    np.testing.assert_array_equal(a.batch.q, b.batch.q)


def test_workers_do_not_change_the_result(puma):
    one = _mc(puma, 5, n=10)
    two = monte_carlo(
        puma,
        fuzzy_ctc(puma),
        "paper",
        T_FINAL,
        DT,
        UNC,
        10,
        5,
        transient=TRANSIENT,
        progress=False,
        workers=2,
    )
    for name in METRIC_NAMES:
        np.testing.assert_array_equal(one.metrics[name], two.metrics[name])


# ---------------------------------------------------------------------------- summaries, plots
def test_percentiles_and_summary(puma):
    mc = _mc(puma, 21, n=15)
    pct = mc.percentiles((10.0, 50.0, 90.0))
    for name in METRIC_NAMES:
        with np.errstate(invalid="ignore"):
            ref = np.percentile(mc.metrics[name], [10.0, 50.0, 90.0], axis=0)
        # numpy interpolates inf - inf to NaN (settling time never reached): we keep inf
        np.testing.assert_array_equal(pct[name], np.where(np.isnan(ref), np.inf, ref))
        assert pct[name].shape == (3, 3)
    s = mc.summary()
    assert s["seed"] == 21 and s["n_plants"] == 15 and s["n_diverged"] == 0
    assert len(s["metrics"]["rms_error"]) == 3
    with pytest.raises(InputError, match=r"percentiles must lie in \[0, 100\]"):
        mc.percentiles((50.0, 150.0))


def test_plots(puma):
    mc = _mc(puma, 4, n=8)
    fig = mc.plot_error_envelope()
    assert len(fig.axes) == 3
    lines = fig.axes[0].get_lines()
    e_med = np.median(np.rad2deg(mc.batch.e[:, :, 0]), axis=1)
    np.testing.assert_allclose(lines[0].get_ydata(), e_med)
    fig2 = mc.plot_metric_distributions(("rms_error", "peak_torque"), bins=5)
    assert len(fig2.axes) == 6
    with pytest.raises(ConfigurationError, match="unknown metrics"):
        mc.plot_metric_distributions(("speed",))
    no_log = _mc(puma, 4, n=4, log_every=0)
    with pytest.raises(ConfigurationError, match="needs q logged"):
        no_log.plot_error_envelope()


def test_exports():
    for name in ("simulate_batch", "monte_carlo", "PlantUncertainty", "Uniform", "BatchDynamics"):
        assert name in pf.__all__ and hasattr(pf, name)
