import numpy as np
import pytest
from matplotlib.figure import Figure

from puma_fuzzy.control.controllers import ComputedTorqueController, classical_ctc
from puma_fuzzy.errors import ConfigurationError
from puma_fuzzy.sim.simulate import simulate
from puma_fuzzy.sim.trajectory import PaperTrajectory
from puma_fuzzy.viz.plotting import plot_figure3, plot_gains, plot_settling, plot_torques


class RampScheduler:
    n_joints = 3

    def gains(self, e, edot):
        return 300 + 1e4 * np.abs(e), 35 + 10 * np.abs(edot)


@pytest.fixture(scope="module")
def runs(puma):
    traj = PaperTrajectory()
    a = simulate(puma, classical_ctc(puma, name="CTC"), traj, 0.5, 1e-3, progress=False)
    b = simulate(
        puma,
        ComputedTorqueController(puma, scheduler=RampScheduler(), name="FLC"),
        traj,
        0.5,
        1e-3,
        progress=False,
    )
    return {"CTC": a, "FLC": b}


def test_figure3_layout_and_data(runs):
    fig = plot_figure3(runs, t_max=0.3)
    assert isinstance(fig, Figure)
    axes = fig.axes
    assert len(axes) == 6  # 2 rows x 3 joints
    top, bottom = axes[0], axes[3]  # joint 1: positions, error
    labels = [ln.get_label() for ln in top.lines]
    assert labels == ["$q_d$", "q, CTC", "q, FLC"]
    w = runs["CTC"].t <= 0.3
    np.testing.assert_allclose(top.lines[0].get_ydata(), np.rad2deg(runs["CTC"].q_d[w, 0]))
    np.testing.assert_allclose(bottom.lines[1].get_ydata(), np.rad2deg(runs["FLC"].e[w, 0]))
    assert "error" in bottom.get_ylabel() and "deg" in bottom.get_ylabel()
    fig_rad = plot_figure3(list(runs.values()), joints=[2], units="rad")
    assert len(fig_rad.axes) == 2
    np.testing.assert_allclose(fig_rad.axes[1].lines[0].get_ydata(), runs["CTC"].e[:, 2])


def test_gains_and_torques(runs, puma):
    fig = plot_gains(runs)
    kp_ax = fig.axes[0]
    np.testing.assert_allclose(kp_ax.lines[1].get_ydata(), runs["FLC"].Kp[:, 0])
    assert kp_ax.lines[1].get_ydata().max() > 300  # the ramp raised the gain
    fig = plot_torques(runs["FLC"], tau_max=puma.tau_max)
    ax = fig.axes[1]
    np.testing.assert_allclose(ax.lines[0].get_ydata(), runs["FLC"].tau[:, 1])
    assert sorted(ln.get_ydata()[0] for ln in ax.lines[1:]) == [-puma.tau_max[1], puma.tau_max[1]]


def test_settling_bars(puma):
    import dataclasses

    from puma_fuzzy.sim.scenarios import SCENARIOS
    from puma_fuzzy.studies.compare import compare

    sc = dataclasses.replace(SCENARIOS["friction"], t_final=1.0, transient=0.5)
    cmp = compare([sc], ["ctc", "pd_g"], model=puma, equal_peak=False)
    fig = plot_settling(cmp, "friction")
    bars = fig.axes[0].patches
    assert len(bars) == 2 * 3
    ts = np.concatenate([r.metrics.settling_time for r in cmp.rows])  # bars grouped by controller
    assert np.isinf(ts).sum() >= 3  # uncompensated friction: CTC never settles
    for b, t in zip(bars, ts, strict=True):
        assert (b.get_hatch() == "//") == bool(np.isinf(t))
        assert b.get_height() == pytest.approx(1.0 if np.isinf(t) else t)
    with pytest.raises(ConfigurationError, match="no rows for scenario 'paper'"):
        plot_settling(cmp, "paper")


def test_plot_errors(runs):
    with pytest.raises(
        ConfigurationError, match=r"joints \[5\] out of range: the results have 3 joints"
    ):
        plot_figure3(runs, joints=[5])
    with pytest.raises(ConfigurationError, match="units must be 'deg' or 'rad'"):
        plot_figure3(runs, units="grad")
    with pytest.raises(ConfigurationError, match="results is empty"):
        plot_gains({})
    with pytest.raises(ConfigurationError, match="results must be a SimulationResult"):
        plot_torques(42)
