import numpy as np
import pytest
from matplotlib.figure import Figure

from puma_fuzzy import GainScheduler
from puma_fuzzy.control.controllers import ComputedTorqueController, classical_ctc
from puma_fuzzy.errors import ConfigurationError
from puma_fuzzy.sim.simulate import simulate
from puma_fuzzy.sim.trajectory import PaperTrajectory
from puma_fuzzy.viz.plotting import plot_figure3, plot_gains, plot_settling, plot_torques


class RampScheduler(GainScheduler):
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


# ------------------------------------------------------------- what a reader sees


@pytest.fixture(scope="module")
def scenario_runs(puma):
    """Classical and fuzzy CTC on 'exact' and 'disturbance' (step torque from 3 s), 4 s each."""
    import dataclasses

    from puma_fuzzy.control.controllers import fuzzy_ctc
    from puma_fuzzy.sim.scenarios import SCENARIOS

    out = {}
    for name in ("exact", "disturbance"):
        sc = dataclasses.replace(SCENARIOS[name], t_final=4.0)
        out[name] = {
            "CTC": sc.run(classical_ctc(puma, name="CTC"), puma),
            "FLC": sc.run(fuzzy_ctc(puma, name="FLC"), puma),
        }
    return out


def _pixels(fig) -> np.ndarray:
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())


def test_figures_are_managed_by_pyplot(runs, puma):
    import matplotlib.pyplot as plt

    for fig in (plot_figure3(runs), plot_gains(runs), plot_torques(runs, tau_max=puma.tau_max)):
        assert fig.number in plt.get_fignums(), "plt.show() / inline backends would not show it"


def test_titles_name_the_scenario_and_the_window(scenario_runs):
    runs = scenario_runs["disturbance"]
    for fig in (plot_figure3(runs), plot_gains(runs), plot_torques(runs)):
        title = fig.get_suptitle()
        assert "Scenario 'disturbance'" in title and "first 5 s" not in title
    assert "first 2 s" in plot_figure3(scenario_runs["exact"]).get_suptitle()


def test_window_shows_the_disturbance(scenario_runs):
    from puma_fuzzy.viz.plotting import auto_window

    assert auto_window(scenario_runs["disturbance"]) == pytest.approx(4.0)  # 3 s + 2 s, capped
    assert auto_window(scenario_runs["exact"]) == pytest.approx(2.0)  # settles well before 2 s
    fig = plot_figure3(scenario_runs["disturbance"])
    err = fig.axes[3]
    assert err.lines[1].get_xdata()[-1] > 3.5  # the error after the step is drawn
    assert any("disturbance from 3 s" in ln.get_label() for ln in err.lines)


def test_figures_of_different_runs_differ(scenario_runs):
    a = _pixels(plot_figure3(scenario_runs["exact"], title="same title"))
    b = _pixels(plot_figure3(scenario_runs["disturbance"], title="same title"))
    assert a.shape != b.shape or np.abs(a.astype(int) - b.astype(int)).max(axis=-1).mean() > 0.01


def test_settling_band_is_drawn(runs):
    fig = plot_figure3(runs)
    for ax in fig.axes[3:]:  # the error panels, degrees
        bands = [p for p in ax.patches if "settling band" in p.get_label()]
        assert len(bands) == 1
        assert bands[0].get_label() == "settling band $\\pm$0.1 deg"
    labels = fig.axes[3].get_legend_handles_labels()[1]
    assert "settling band $\\pm$0.1 deg" in labels


def test_effort_limits_have_their_own_colour_and_a_legend_entry(runs, puma):
    from matplotlib.colors import to_rgba

    fig = plot_torques(runs, tau_max=puma.tau_max)
    for ax, lim in zip(fig.axes, puma.tau_max, strict=True):
        limit = [ln for ln in ax.lines if ln.get_label().startswith("effort limit")]
        assert len(limit) == 1 and f"{lim:.4g} N m" in limit[0].get_label()
        assert ax.get_legend() is not None
        assert limit[0].get_label() in [t.get_text() for t in ax.get_legend().get_texts()]
        controllers = {to_rgba(ln.get_color()) for ln in ax.lines if ln not in limit}
        controllers.discard(to_rgba(limit[0].get_color()))
        assert to_rgba(limit[0].get_color()) not in controllers
        assert len(controllers) == 2


def test_every_axis_has_a_label_with_units(runs, puma):
    for fig in (plot_figure3(runs), plot_gains(runs), plot_torques(runs, tau_max=puma.tau_max)):
        for ax in fig.axes:
            assert "(s)" in ax.get_xlabel()
            assert "(" in ax.get_ylabel() and ")" in ax.get_ylabel()


def test_settling_legend_says_peak_is_over_joints(puma):
    import dataclasses

    from puma_fuzzy.sim.scenarios import SCENARIOS
    from puma_fuzzy.studies.compare import compare

    sc = dataclasses.replace(SCENARIOS["exact"], t_final=1.0, transient=0.5)
    cmp = compare([sc], ["ctc"], model=puma, equal_peak=False)
    fig = plot_settling(cmp, "exact")
    leg = fig.axes[0].get_legend()
    assert "over the joints" in leg.get_title().get_text()
    assert "Scenario 'exact'" in fig.axes[0].get_title()
    assert "deg" in fig.axes[0].get_ylabel() and "(s)" in fig.axes[0].get_ylabel()


def test_window_argument_errors(runs):
    with pytest.raises(ConfigurationError, match="t_max must be a time .* or 'auto'; got 'x'"):
        plot_figure3(runs, t_max="x")
    fig = plot_figure3(runs, t_max=None)  # the whole run
    np.testing.assert_allclose(fig.axes[0].lines[1].get_xdata(), runs["CTC"].t)


def test_monte_carlo_figures_explain_themselves(puma):
    import puma_fuzzy as pf
    from puma_fuzzy.studies.uncertainty import Uniform

    mc = pf.monte_carlo(
        puma,
        classical_ctc(puma, name="CTC"),
        PaperTrajectory(),
        0.5,
        1e-3,
        pf.PlantUncertainty(mass_scale=Uniform(0.8, 1.2)),
        8,
        seed=3,
        progress=False,
        transient=0.25,
    )
    fig = mc.plot_metric_distributions(("rms_error", "iae", "peak_torque"), bins=5)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[0] == "RMS tracking error, waist" and "rms_error" not in " ".join(titles)
    xlabels = [ax.get_xlabel() for ax in fig.axes]
    assert xlabels[0] == "RMS tracking error (deg)"
    assert xlabels[3].endswith("(deg s)") and xlabels[6].endswith("(N m)")
    assert all(ax.get_ylabel() == "plants" for ax in fig.axes)
    legend = [t.get_text() for t in fig.axes[2].get_legend().get_texts()]
    assert legend == ["plants", "5 %", "median", "95 %"]
    rad = mc.plot_metric_distributions(("rms_error",), degrees=False)
    assert rad.axes[0].get_xlabel() == "RMS tracking error (rad)"
    env = mc.plot_error_envelope()
    assert "deg" in env.axes[0].get_ylabel() and env.axes[-1].get_xlabel() == "t (s)"
    assert env.axes[0].get_title().startswith("Tracking error of CTC over 8 plants")


# ------------------------------------------------------- reprs, CSV units, --version


def test_short_reprs(runs, puma):
    import dataclasses

    import puma_fuzzy as pf
    from puma_fuzzy.sim.scenarios import SCENARIOS
    from puma_fuzzy.studies.uncertainty import Uniform

    text = repr(runs["CTC"])
    assert text.startswith("SimulationResult(controller='CTC'") and len(text) < 200
    assert "501 samples" in text and "3 joints" in text
    mc = pf.monte_carlo(
        puma,
        classical_ctc(puma, name="CTC"),
        PaperTrajectory(),
        0.2,
        1e-3,
        pf.PlantUncertainty(mass_scale=Uniform(0.9, 1.1)),
        5,
        seed=2,
        progress=False,
        transient=0.1,
    )
    for obj, start in ((mc, "MonteCarloResult(seed=2, 5 plants"), (mc.batch, "BatchResult(")):
        assert repr(obj).startswith(start) and len(repr(obj)) < 250
        assert str(obj) == repr(obj)
    sc = dataclasses.replace(SCENARIOS["exact"], t_final=0.2, transient=0.1)
    cmp = pf.compare([sc], ["ctc"], model=puma, equal_peak=False, progress_bar=False)
    assert repr(cmp) == (
        "Comparison(1 run: scenarios [exact] x controllers ['ctc']; "
        ".table(), .verdicts(), .results[(scenario, controller)])"
    )


def test_metrics_csv_header_has_units(puma, tmp_path):
    import csv
    import dataclasses

    import puma_fuzzy as pf
    from puma_fuzzy.sim.scenarios import SCENARIOS

    sc = dataclasses.replace(SCENARIOS["exact"], t_final=0.2, transient=0.1)
    cmp = pf.compare([sc], ["ctc"], model=puma, equal_peak=False, progress_bar=False)
    with cmp.to_csv(tmp_path / "m.csv").open() as fh:
        header = next(csv.reader(fh))
    assert header[:4] == ["scenario", "controller", "label", "joint"]
    for name in (
        "settling_time_s",
        "rms_error_rad",
        "iae_rad_s",
        "itae_rad_s2",
        "peak_torque_Nm",
        "band_rad",
        "kp_min_per_s2",
        "kv_max_per_s",
    ):
        assert name in header
    assert "rms_error" not in header


def test_compare_progress_bar(puma, capsys):
    import dataclasses

    import puma_fuzzy as pf
    from puma_fuzzy.sim.scenarios import SCENARIOS

    sc = dataclasses.replace(SCENARIOS["exact"], t_final=0.1, transient=0.05)
    pf.compare([sc], ["ctc", "pd_g"], model=puma, equal_peak=False, progress_bar=True)
    err = capsys.readouterr().err
    assert "compare" in err and "0/2" in err and "exact: pd_g" in err
    pf.compare([sc], ["ctc"], model=puma, equal_peak=False, progress=lambda m: None)
    assert capsys.readouterr().err == ""  # a progress callback replaces the bar


def test_cli_version(capsys):
    import puma_fuzzy
    from puma_fuzzy import cli

    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"puma-fuzzy {puma_fuzzy.__version__}"


@pytest.mark.slow
def test_cli_disturbance_figures_differ_from_the_exact_ones(tmp_path):
    from PIL import Image

    from puma_fuzzy import cli

    out = tmp_path / "out"
    argv = ["compare", "--scenario", "exact", "--scenario", "disturbance", "--out", str(out)]
    argv += ["--controllers", "ctc,fuzzy", "--no-equal-peak", "--t-final", "4", "-q"]
    assert cli.main(argv) == 0
    for kind in ("figure3", "figure3_all", "gains", "torques"):
        a = np.asarray(Image.open(out / f"{kind}_exact.png").convert("RGB"), dtype=int)
        b = np.asarray(Image.open(out / f"{kind}_disturbance.png").convert("RGB"), dtype=int)
        assert a.shape != b.shape or np.abs(a - b).max(axis=-1).mean() > 0.005, kind
