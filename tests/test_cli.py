import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from puma_fuzzy import cli
from puma_fuzzy.results.result import SimulationResult


@pytest.mark.slow  # five controllers and every figure: about 3 s
def test_compare_writes_the_files_it_promises(tmp_path, capsys):
    out = tmp_path / "cmp"
    rc = cli.main(
        [
            "compare",
            "--scenario",
            "paper",
            "--t-final",
            "0.6",
            "--out",
            str(out),
            "--quiet",
            "--save-results",
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "Fuzzy CTC" in printed and "CTC equal peak torque" in printed and "Verdict" in printed
    doc = json.loads((out / "metrics.json").read_text())
    keys = [r["controller"] for r in doc["rows"]]
    assert keys == ["ctc", "fuzzy", "ctc_max", "pd_g", "ctc_equal_peak"]
    assert doc["scenarios"]["paper"]["t_final"] == 0.6
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert len(rows) == 5 * 3
    for name in (
        "figure3_paper",
        "figure3_all_paper",
        "gains_paper",
        "torques_paper",
        "settling_paper",
    ):
        data = (out / f"{name}.png").read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    saved = SimulationResult.load(out / "result_paper_fuzzy.npz")
    assert saved.n_samples == 601
    np.testing.assert_allclose(saved.t[-1], 0.6)
    # the JSON holds the same numbers as the saved run
    from puma_fuzzy.results.metrics import compute_metrics

    m = compute_metrics(saved, transient=0.3)
    np.testing.assert_allclose(doc["rows"][1]["peak_torque"], m.peak_torque)


def test_simulate_writes_result_csv_and_plot(tmp_path, capsys):
    npz, csv_path, png = tmp_path / "r.npz", tmp_path / "r.csv", tmp_path / "r.png"
    rc = cli.main(
        [
            "simulate",
            "--controller",
            "ctc",
            "--scenario",
            "exact",
            "--t-final",
            "0.2",
            "--integrator",
            "rk4",
            "--out",
            str(npz),
            "--csv",
            str(csv_path),
            "--plot",
            str(png),
            "--quiet",
        ]
    )
    assert rc == 0
    res = SimulationResult.load(npz)
    assert res.meta["integrator"] == "rk4" and res.meta["scenario"] == "exact"
    with csv_path.open() as fh:
        assert sum(1 for _ in fh) == 1 + 201
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert "settling time (s)" in capsys.readouterr().out


def test_scenarios_listing(capsys):
    assert cli.main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("exact") and "saturated" in out


def test_toolkit_errors_exit_2_with_message(capsys, tmp_path):
    assert (
        cli.main(["simulate", "--scenario", "nowhere", "--out", str(tmp_path / "x.npz"), "-q"]) == 2
    )
    assert "error: unknown scenario 'nowhere'" in capsys.readouterr().err
    assert (
        cli.main(
            [
                "simulate",
                "--dt",
                "0.0007",
                "--t-final",
                "0.01",
                "-q",
                "--out",
                str(tmp_path / "x.npz"),
            ]
        )
        == 2
    )
    assert "must be a whole multiple of dt" in capsys.readouterr().err
    assert (
        cli.main(["animate", str(tmp_path / "missing.npz"), "--html", str(tmp_path / "a.html")])
        == 2
    )
    assert "no result file at" in capsys.readouterr().err


def test_animate_without_viewer_says_what_is_missing(monkeypatch, capsys, tmp_path):
    real = cli.importlib.import_module

    def fake(name, *a, **k):
        if name == "puma_fuzzy.viz.viewer":
            raise ImportError("No module named 'meshcat'")
        return real(name, *a, **k)

    monkeypatch.setattr(cli.importlib, "import_module", fake)
    assert cli.main(["animate", "r.npz", "--html", str(tmp_path / "a.html")]) == 2
    assert "needs puma_fuzzy.viz.viewer (meshcat)" in capsys.readouterr().err


def test_bad_choice_is_argparse_error(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["simulate", "--controller", "lqr"])
    assert info.value.code == 2
    assert "invalid choice: 'lqr'" in capsys.readouterr().err


def test_python_dash_m_entry_point():
    proc = subprocess.run(
        [sys.executable, "-m", "puma_fuzzy", "--help"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0 and "compare" in proc.stdout and "animate" in proc.stdout
