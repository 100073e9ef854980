"""One plotting rule for results: every result object has ``.plot()`` returning its Figure.

Each test checks what the figure holds against the result's own arrays (line data, bar
heights), its titles, units and legend, and that pyplot manages it (it shows inline).
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure

import puma_fuzzy as pf
from puma_fuzzy.studies.conditions import Conditions
from puma_fuzzy.studies.cost import Cost
from puma_fuzzy.studies.families import FixedGains, Param

HOLD = pf.CallableTrajectory(lambda t: (np.zeros(3), np.zeros(3), np.zeros(3)), n_joints=3)


def _managed(fig: Figure) -> bool:
    return isinstance(fig, Figure) and fig.number in plt.get_fignums()


@pytest.fixture(scope="module")
def run(puma):
    return pf.simulate(puma, pf.fuzzy_ctc(puma), pf.PaperTrajectory(), 0.4, 1e-3, progress=False)


def test_simulation_result_plot_is_figure3_of_the_run(run):
    fig = run.plot()
    assert _managed(fig)
    assert len(fig.axes) == 6  # positions and errors, 3 joints
    top, bottom = fig.axes[0], fig.axes[3]
    label = run.meta["controller"]
    assert [ln.get_label() for ln in top.lines] == ["$q_d$", f"q, {label}"]
    np.testing.assert_allclose(top.lines[0].get_xdata(), run.t)
    np.testing.assert_allclose(top.lines[0].get_ydata(), np.rad2deg(run.q_d[:, 0]))
    np.testing.assert_allclose(top.lines[1].get_ydata(), np.rad2deg(run.q[:, 0]))
    np.testing.assert_allclose(bottom.lines[0].get_ydata(), np.rad2deg(run.e[:, 0]))
    assert top.get_ylabel() == "position (deg)" and bottom.get_xlabel() == "t (s)"
    assert "error" in bottom.get_ylabel() and "(deg)" in bottom.get_ylabel()
    legend = [t.get_text() for t in bottom.get_legend().get_texts()]
    assert any("settling band" in x for x in legend)
    assert "tracking error" in fig.get_suptitle()
    assert top.get_title().startswith("Fig. 3(a) segment 1")
    rad = run.plot(units="rad", joints=[2])  # options go to plot_figure3
    assert len(rad.axes) == 2 and rad.axes[0].get_ylabel() == "position (rad)"
    np.testing.assert_allclose(rad.axes[1].lines[0].get_ydata(), run.e[:, 2])


def test_simulation_result_gains_and_torques(run, puma):
    gains = run.plot_gains()
    assert _managed(gains) and len(gains.axes) == 6
    np.testing.assert_allclose(gains.axes[0].lines[0].get_ydata(), run.Kp[:, 0])
    np.testing.assert_allclose(gains.axes[3].lines[0].get_ydata(), run.Kv[:, 0])
    assert gains.axes[0].get_ylabel() == "$K_p$ (1/s$^2$)"
    assert run.Kp[:, 0].max() > 300  # the fuzzy scheduler raised the gain
    torques = run.plot_torques(tau_max=puma.tau_max)
    assert _managed(torques) and len(torques.axes) == 3
    np.testing.assert_allclose(torques.axes[1].lines[0].get_ydata(), run.tau[:, 1])
    assert torques.axes[1].get_ylabel() == r"$\tau$ (N m)"
    assert "joint torques" in torques.get_suptitle()


@pytest.fixture(scope="module")
def batch(puma):
    plants = [puma.perturbed(mass_scale=s) for s in (0.8, 1.0, 1.3)]
    return pf.simulate_batch(
        plants, pf.classical_ctc(puma), pf.PaperTrajectory(), 0.3, 1e-3, progress=False,
        transient=0.1,
    )  # fmt: skip


def test_batch_result_plot_is_the_error_envelope(batch):
    fig = batch.plot()
    assert _managed(fig)
    assert len(fig.axes) == 3  # one panel per joint
    e = np.rad2deg(batch.e)  # (T, B, n)
    for j, ax in enumerate(fig.axes):
        median = ax.lines[0]
        assert median.get_label() == "50 %"
        np.testing.assert_allclose(median.get_xdata(), batch.t)
        np.testing.assert_allclose(median.get_ydata(), np.median(e[:, :, j], axis=1))
        assert ax.get_ylabel().endswith("(deg)")
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["min-max", "5-95 %", "50 %"]
    assert fig.axes[0].get_title().endswith("over 3 plants (envelope per joint)")
    assert fig.axes[-1].get_xlabel() == "t (s)"
    rad = batch.plot(degrees=False)
    np.testing.assert_allclose(
        rad.axes[1].lines[0].get_ydata(), np.median(batch.e[:, :, 1], axis=1)
    )
    hist = batch.plot_metric_distributions(("rms_error",), bins=3)
    assert _managed(hist) and len(hist.axes) == 3
    assert hist.axes[0].get_xlabel() == "RMS tracking error (deg)"


def test_monte_carlo_result_plot_is_its_batch_plot(puma):
    mc = pf.monte_carlo(
        puma, pf.classical_ctc(puma, name="CTC"), pf.PaperTrajectory(), 0.3, 1e-3,
        pf.PlantUncertainty(mass_scale=pf.Uniform(0.8, 1.2)), 4, seed=1, progress=False,
        transient=0.1,
    )  # fmt: skip
    a, b = mc.plot(), mc.batch.plot()
    assert _managed(a)
    assert a.axes[0].get_title() == b.axes[0].get_title()
    assert a.axes[0].get_title().startswith("Tracking error of CTC over 4 plants")
    for x, y in zip(a.axes, b.axes, strict=True):
        np.testing.assert_array_equal(x.lines[0].get_ydata(), y.lines[0].get_ydata())


@pytest.fixture(scope="module")
def tuned(puma):
    pytest.importorskip("optuna")
    cond = Conditions.make(
        puma, errors=np.deg2rad([[3.0, 3.0, 3.0], [-2.0, 4.0, -6.0]]), trajectory=HOLD,
        t_final=0.3, dt=2e-3, label="two steps",
    )  # fmt: skip
    fam = FixedGains(Kp=Param(50.0, 3000.0, log=True), Kv=Param(5.0, 100.0, log=True))
    cost = Cost({"ise": 1.0, "variation_rate": 1e-3}, peak_torque=400.0)
    res = pf.tune(fam, puma, cond, cost, n_trials=16, batch_size=16, sampler="random", seed=0)
    return res, fam, cond, cost


def test_tuning_result_plot_front(tuned):
    res = tuned[0]
    fig = res.plot_front("ise", "variation_rate")
    assert _managed(fig) and len(fig.axes) == 1
    ax = fig.axes[0]
    front = res.front("ise", "variation_rate")
    by_label = {ln.get_label(): ln for ln in ax.lines}
    step = by_label[f"non-dominated front ({len(front)})"]
    np.testing.assert_allclose(step.get_xdata(), [t["terms"]["ise"] for t in front])
    np.testing.assert_allclose(step.get_ydata(), [t["terms"]["variation_rate"] for t in front])
    feasible = [t for t in res.trials if t["feasible"]]
    n_bad = len(res.trials) - len(feasible)
    best = min(feasible, key=lambda t: t["value"])
    star = by_label[f"best: cost {best['value']:.4g}"]
    assert star.get_xdata()[0] == best["terms"]["ise"]
    dots = by_label[f"feasible trials ({len(feasible)})"]
    assert len(dots.get_xdata()) == len(feasible)
    assert (f"infeasible trials ({n_bad})" in by_label) == (n_bad > 0)
    assert ax.get_xlabel() == "integral of squared error (ISE), summed over the joints (rad^2 s)"
    assert ax.get_ylabel().endswith("(N m/s)")
    assert ax.get_title() == "Tuning 'fixed gains': 16 trials, random"
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(x.startswith("best: cost") for x in legend)
    assert res.plot().axes[0].get_title() == ax.get_title()  # plot() is the front
    with pytest.raises(pf.ConfigurationError, match="front terms must be among"):
        res.plot_front("ise", "smoothness")


def test_evaluation_plot_bars_are_the_costs_per_condition(tuned, puma):
    res, fam, cond, cost = tuned
    ev = pf.evaluate(fam, puma, {"Kp": 900.0, "Kv": 60.0}, cond, cost)
    fig = ev.plot()
    assert _managed(fig)
    shown = [ax for ax in fig.axes if ax.get_visible()]
    nonzero = [k for k, v in ev.terms.items() if np.any(v != 0)]
    assert len(shown) == 1 + len(nonzero)
    cost_ax = shown[0]
    heights = [b.get_height() for b in cost_ax.patches]
    np.testing.assert_allclose(heights, ev.cost)
    assert cost_ax.get_title() == "cost per condition" and cost_ax.get_xlabel() == "condition"
    legend = [t.get_text() for t in cost_ax.get_legend().get_texts()]
    assert legend == [f"mean {ev.cost.mean():.4g}"] and ev.feasible
    ise_ax = next(ax for ax in shown if ax.get_title() == "ise")
    np.testing.assert_allclose([b.get_height() for b in ise_ax.patches], ev.terms["ise"])
    assert ise_ax.get_ylabel().endswith("(rad^2 s)")
    assert fig.get_suptitle().startswith("Evaluation on 'two steps': 2 conditions")
    only = ev.plot(terms=["peak_torque"])
    assert len([ax for ax in only.axes if ax.get_visible()]) == 2
    with pytest.raises(pf.ConfigurationError, match="unknown terms"):
        ev.plot(terms=["smoothness"])
