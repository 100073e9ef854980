"""The notebook gain explorer, driven programmatically: sliders in, figure and metrics out.

The oracle is a direct ``pf.simulate`` of the same gains, scheduler and plant, built here
without the explorer. No timing here: the redraw time is benchmarks/bench_explorer.py's.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

import puma_fuzzy as pf

pytest.importorskip("ipywidgets")

from puma_fuzzy.viz.explorer import PARAMETERS, GainExplorer  # noqa: E402

DEG = math.pi / 180.0
T_FINAL = 0.6  # s: short runs, the explorer's default is 2 s


@pytest.fixture(scope="module")
def explorer(puma):
    return pf.viz.explore(puma, t_final=T_FINAL, viewer=pf.Viewer(live=False))


def _direct(robot, p, plant):
    """The same two runs without the explorer (the paper scenario: at rest at q = 0)."""
    scheduler = pf.paper_scheduler(
        3, G1=p["G1"] / DEG, G2=p["G2"] / DEG, Kp_min=p["Kp_min"], Kp_max=p["Kp_max"],
        Kv_min=p["Kv_min"], Kv_max=p["Kv_max"], peak=p["peak"],
    )  # fmt: skip
    ctc = pf.classical_ctc(robot, p["Kp"], p["Kv"])
    fuzzy = pf.fuzzy_ctc(robot, scheduler)
    traj = pf.PaperTrajectory()
    return {
        "CTC": pf.simulate(plant, ctc, traj, T_FINAL, 1e-3, progress=False),
        "Fuzzy CTC": pf.simulate(plant, fuzzy, traj, T_FINAL, 1e-3, progress=False),
    }


def _line(ex, key, label, j):
    return ex.lines[(key, label, j)]


def test_it_is_a_widget_with_the_sliders_the_issue_names(explorer):
    import ipywidgets

    assert isinstance(explorer, GainExplorer)
    assert isinstance(explorer.widget, ipywidgets.VBox)
    for name in ("Kp", "Kv", "Kp_min", "Kp_max", "Kv_min", "Kv_max", "G1", "G2", "peak"):
        assert name in explorer.sliders
    assert set(explorer.sliders) == set(PARAMETERS)
    assert explorer.scenario_choice.value == "paper"
    assert set(explorer.scenario_choice.options) >= {"paper", "mass", "friction", "exact"}
    labels = [s.description for s in explorer.sliders.values()]
    assert "G1 (1/deg)" in labels and "CTC Kp (1/s²)" in labels  # units on every slider
    assert len(explorer.figure.axes) == 12  # q, error, Kp, Kv for 3 joints
    assert explorer.image.value[:8] == b"\x89PNG\r\n\x1a\n"
    assert explorer.axes[1, 0].get_ylabel() == "error $q_d - q$ (deg)"
    assert "settling time (s)" in explorer.metrics.value


def test_slider_changes_redraw_what_a_direct_simulation_gives(explorer, puma):
    before_e = _line(explorer, "e", "Fuzzy CTC", 1).get_ydata().copy()
    before_metrics = explorer.metrics.value
    before_image = explorer.image.value
    p = {"G1": 0.3, "G2": 0.05, "peak": 0.3, "Kp_max": 2000.0, "Kv_max": 90.0,
         "Kp": 500.0, "Kv": 45.0, "mass_scale": 1.3, "payload": 1.0}  # fmt: skip
    explorer.set(**p)
    params = explorer.params
    for k, v in p.items():
        assert params[k] == pytest.approx(v, rel=0.03)  # log sliders round to their step
    plant = puma.perturbed(mass_scale=params["mass_scale"], payload_mass=params["payload"])
    direct = _direct(puma, params, plant)
    k = explorer.stride
    for label, r in direct.items():
        for j in range(3):
            np.testing.assert_allclose(_line(explorer, "q", label, j).get_xdata(), r.t[::k])
            np.testing.assert_allclose(
                _line(explorer, "e", label, j).get_ydata(), np.rad2deg(r.e[::k, j]), atol=1e-9
            )
            np.testing.assert_allclose(
                _line(explorer, "Kp", label, j).get_ydata(), r.Kp[::k, j], rtol=1e-9
            )
            np.testing.assert_allclose(
                _line(explorer, "Kv", label, j).get_ydata(), r.Kv[::k, j], rtol=1e-9
            )
    np.testing.assert_allclose(_line(explorer, "Kp", "CTC", 0).get_ydata(), params["Kp"])
    assert direct["Fuzzy CTC"].Kp.max() > 1200  # the raised bound is used
    assert not np.allclose(_line(explorer, "e", "Fuzzy CTC", 1).get_ydata(), before_e)
    # the metrics table and the image follow
    assert explorer.metrics.value != before_metrics
    assert explorer.image.value != before_image
    m = pf.compute_metrics(direct["Fuzzy CTC"], transient=0.5 * T_FINAL)
    rms = " / ".join(f"{x:.3f}" for x in np.rad2deg(m.rms_error))
    assert rms in explorer.metrics.value
    assert "payload 1.0 kg" in explorer.status.value and "SN/SP peak 0.30" in explorer.status.value
    explorer.reset()  # the paper's gains, the plant kept
    assert explorer.params["G1"] == pytest.approx(0.1) and explorer.params["Kp"] == 300.0
    assert explorer.params["mass_scale"] == pytest.approx(1.3)


def test_moving_one_slider_redraws_once(explorer):
    draws = []
    original = explorer._render
    explorer._render = lambda *a: draws.append(a) or original(*a)
    try:
        old = _line(explorer, "e", "Fuzzy CTC", 0).get_ydata().copy()
        explorer.sliders["G1"].value = 0.05  # as a person's drag ends
        assert len(draws) == 1
        assert not np.allclose(_line(explorer, "e", "Fuzzy CTC", 0).get_ydata(), old)
        explorer.set(G1=0.1, peak=0.5)  # several values: still one redraw
        assert len(draws) == 2
    finally:
        explorer._render = original


def test_scenario_choice_brings_its_plant_mismatch(explorer, puma):
    explorer.scenario_choice.value = "mass"
    assert explorer.params["mass_scale"] == pytest.approx(1.2)
    assert explorer.params["payload"] == pytest.approx(2.0)
    sc = pf.get_scenario("mass")
    r = explorer.results["CTC"]
    assert r.meta["scenario"] == "mass" and r.t[-1] == pytest.approx(T_FINAL)
    direct = pf.simulate(
        sc.plant(puma), pf.classical_ctc(puma, explorer.params["Kp"], explorer.params["Kv"],
                                         friction_compensation=sc.friction_compensation),
        sc.trajectory, T_FINAL, 1e-3, progress=False,
    )  # fmt: skip
    np.testing.assert_allclose(r.e, direct.e, atol=1e-12)
    assert "Scenario 'mass'" in explorer.status.value
    explorer.set(scenario="paper")
    assert explorer.params["mass_scale"] == 1.0 and explorer.params["payload"] == 0.0


def test_button_sends_the_runs_to_meshcat(explorer):
    explorer.viewer_button.click()
    viewer = explorer.viewer
    assert viewer.duration == pytest.approx(T_FINAL)
    groups = {c["path"] for c in viewer.recorded_commands() if c["type"] == "set_transform"}
    assert "/meshcat/CTC" in groups and "/meshcat/Fuzzy CTC" in groups
    assert explorer.viewer_link.value == "sent"  # offline viewer: no link to open


def test_bad_values_say_what_is_allowed(explorer, puma):
    with pytest.raises(pf.ConfigurationError, match=r"unknown explorer parameters \['g1'\]"):
        explorer.set(g1=0.2)
    with pytest.raises(pf.ConfigurationError, match=r"G1 = 5.0 is outside .*\[0.01, 1.0\]"):
        explorer.set(G1=5.0)
    with pytest.raises(pf.ConfigurationError, match="unknown scenario 'moon'"):
        explorer.set(scenario="moon")
    with pytest.raises(pf.ConfigurationError, match="3-joint arm"):
        pf.viz.explore(pf.load_robot("ur5"))


@pytest.mark.slow  # a fresh interpreter: about 1.5 s
def test_import_puma_fuzzy_does_not_import_ipywidgets():
    code = "import sys, puma_fuzzy as pf; print('ipywidgets' in sys.modules, callable(pf.explore))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"]


@pytest.mark.slow  # full draws to compare pixel for pixel: about 3 s
def test_redrawing_only_what_changed_gives_the_full_figure(explorer):
    """Lines over the saved background = a full draw, pixel for pixel, on every path.

    Paths: lines only; a rescale whose panels are drawn alone into their cells; a rescale
    whose panels come back from the ones rendered before for the same ranges.
    """
    import io

    from PIL import Image

    def pixels(png):
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    explorer.set(scenario="paper")
    explorer.reset()
    kinds = []
    # A, B (large errors: the error panels rescale), back to A, B, A: the last two rescales
    # find their panels rendered before.
    A = {"Kv": 35.0, "payload": 0.0}
    B = {"Kv": 5.0, "payload": 5.0}
    for values in (B, A, B, A, {"G1": 0.12}, {"peak": 0.45}):
        drawn, rescaled = explorer.panels_drawn, explorer.axes_redraws
        explorer.set(**values)
        assert not explorer.timings["full_draw"]
        drawn, rescaled = explorer.panels_drawn - drawn, explorer.axes_redraws - rescaled
        kinds.append("lines" if not rescaled else "drawn" if drawn else "pasted")
        shown = pixels(explorer.image.value)
        fresh = pixels(explorer._render(True))  # the whole figure drawn again
        assert shown.shape == fresh.shape
        differ = np.argwhere((shown != fresh).any(axis=-1))
        assert differ.size == 0, f"{values}: {len(differ)} pixels differ, e.g. {differ[:3]}"
        for ax in explorer.axes.flat:  # every line inside its panel's range
            lo, hi = ax.get_ylim()
            ys = np.concatenate([ln.get_ydata() for ln in ax.lines if ln.get_animated()])
            assert lo < np.nanmin(ys) and np.nanmax(ys) < hi, ax.get_ylabel()
    assert {"lines", "drawn", "pasted"} <= set(kinds), kinds
    assert kinds[2:4] == ["pasted", "pasted"], kinds
    legend = [t.get_text() for t in explorer.figure.legends[0].get_texts()]
    assert legend == ["desired $q_d$", "CTC", "Fuzzy CTC", "settling band ±0.1 deg (error panels)"]
    for ax in explorer.axes.flat:  # units on every axes
        assert ax.get_ylabel().endswith(("(deg)", "(1/s$^2$)", "(1/s)"))
    assert explorer.axes[-1, 0].get_xlabel() == "t (s)"
    assert explorer.axes[2, 0].get_yscale() == "log"  # the gains: the sliders' whole range
    assert explorer.axes[2, 0].get_ylim()[0] < PARAMETERS["Kp"].low
    assert explorer.axes[2, 0].get_ylim()[1] > PARAMETERS["Kp"].high
