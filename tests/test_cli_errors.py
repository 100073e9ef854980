"""CLI: each user-caused failure is one `error:` line and exit 2; Ctrl-C keeps finished runs."""

from __future__ import annotations

import csv
import errno
import json
import os
import re

import numpy as np
import pytest

from puma_fuzzy import cli
from puma_fuzzy.results.result import ARRAY_FIELDS, SimulationResult
from puma_fuzzy.sim.scenarios import Scenario

FAST = ["--t-final", "0.05", "-q"]


def _error_line(capsys):
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def files(tmp_path):
    (tmp_path / "adir").mkdir()
    (tmp_path / "dir.html").mkdir()
    (tmp_path / "plain.txt").write_text("not a directory")
    T, z = 11, np.zeros((11, 3))
    SimulationResult(t=np.linspace(0, 1, T), **{k: z for k in ARRAY_FIELDS[1:]}).save(
        tmp_path / "ok.npz"
    )
    return tmp_path


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["simulate", "--out", "{d}/adir"], "--out result file '.*adir' is a directory"),
        (["simulate", "--out", "{d}/plain.txt/r.npz"], "lies under '.*plain.txt', which is a reg"),
        (["simulate", "--out", "{d}/r.npz", "--csv", "{d}/adir"], "--csv file '.*adir' is a dir"),
        (["simulate", "--out", "{d}/r.npz", "--plot", "{d}/p.txt"], "cannot write 'txt' files"),
        (["simulate", "--out", "{d}/r.npz", "--plot", "{d}/adir"], "--plot file '.*' is a dir"),
        (["compare", "--out", "{d}/plain.txt"], "--out '.*plain.txt' is a regular file, not a dir"),
        (["compare", "--out", "{d}/plain.txt/sub"], "lies under '.*plain.txt', which is a regular"),
        (["compare", "--out", "{d}/c", "--controllers", ","], "--controllers ',' names no contr"),
        (["compare", "--out", "{d}/c", "--controllers", "ctc,ctc"], r"lists \['ctc'\] more than"),
        (["animate", "{d}/ok.npz", "--html", "{d}/a.txt"], "--html '.*a.txt' must end in .html"),
        (["animate", "{d}/ok.npz", "--html", "{d}/dir.html"], "--html file '.*dir.html' is a dir"),
        (["animate", "{d}/ok.npz", "--html", "{d}/plain.txt/a.html"], "lies under '.*plain.txt'"),
        (["animate", "{d}/ok.npz", "--html", "{d}/a.html", "--speed", "1e-9"], "MAX_FRAMES=20000"),
    ],
)
def test_bad_output_paths_and_arguments_exit_2_before_any_run(argv, match, files, capsys):
    argv = [a.format(d=files) for a in argv]
    if argv[0] != "animate":
        argv += FAST
    assert cli.main(argv) == 2
    assert re.search(match, _error_line(capsys))
    assert not (files / "r.npz").exists() and not (files / "c").exists()
    assert not (files / "a.html").exists()


def test_unwritable_output_exits_2(files, capsys):
    if os.geteuid() != 0:
        locked = files / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        target = str(locked / "r.npz")
    elif os.path.isdir("/sys/kernel"):
        target = "/sys/kernel/puma_fuzzy_r.npz"  # sysfs refuses new files even to root
    else:  # pragma: no cover
        pytest.skip("no unwritable directory available as root")
    assert cli.main(["simulate", "--out", target, *FAST]) == 2
    assert "is not writable" in _error_line(capsys)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (None, "no result file at '.*missing.npz'"),
        (b"", r"cannot read '.*bad.npz' as a SimulationResult npz \(truncated or corrupted\?\)"),
        ("truncate", r"cannot read '.*bad.npz'"),
        ("flip", r"cannot read '.*bad.npz'"),
        (b"hello, not a zip", r"cannot read '.*bad.npz'"),
    ],
    ids=["missing", "empty", "truncated", "flipped", "text"],
)
def test_missing_or_corrupt_result_exits_2(content, match, files, capsys):
    good = (files / "ok.npz").read_bytes()
    if content == "truncate":
        content = good[: len(good) // 3]
    elif content == "flip":
        data = bytearray(good)
        data[200] ^= 0x10  # inside the first member's compressed data: CRC fails
        content = bytes(data)
    name = "missing.npz" if content is None else "bad.npz"
    if content is not None:
        (files / name).write_bytes(content)
    assert cli.main(["animate", str(files / name), "--html", str(files / "a.html")]) == 2
    assert re.search(match, _error_line(capsys))
    assert not (files / "a.html").exists()


def test_full_disk_while_writing_exits_2_and_keeps_the_earlier_result(files, capsys, monkeypatch):
    out = files / "r.npz"
    out.write_bytes(b"earlier result")
    real_fsync = os.fsync

    def full_disk(fd):
        real_fsync(fd)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)
    assert cli.main(["simulate", "--controller", "ctc", "--out", str(out), *FAST]) == 2
    line = _error_line(capsys)
    assert "No space left on device" in line and "r.npz" in line
    assert out.read_bytes() == b"earlier result"
    assert [p.name for p in files.iterdir() if p.name.startswith(".")] == []


def test_ctrl_c_in_compare_writes_the_finished_runs_and_exits_130(files, capsys, monkeypatch):
    real_run = Scenario.run
    calls = []

    def run_then_interrupt(self, controller, plant, **kw):
        calls.append(controller.name)
        if len(calls) > 1:
            raise KeyboardInterrupt
        return real_run(self, controller, plant, **kw)

    monkeypatch.setattr(Scenario, "run", run_then_interrupt)
    out = files / "cmp"
    out.mkdir()
    (out / "metrics.json").write_text('{"rows": "an earlier complete run"}')
    argv = ["compare", "--out", str(out), "--controllers", "ctc,fuzzy,pd_g", "--save-results"]
    assert cli.main([*argv, "--t-final", "0.1", "-q"]) == cli.EXIT_INTERRUPTED == 130
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "interrupted: 1 of 4 runs had finished (paper/ctc)" in err
    assert "metrics.partial.json" in err and "metrics.partial.csv" in err
    assert "metrics.json of an earlier run left as it was" in err
    assert (out / "metrics.json").read_text() == '{"rows": "an earlier complete run"}'
    doc = json.loads((out / "metrics.partial.json").read_text())
    assert doc["partial"] is True
    assert doc["missing"] == [
        {"scenario": "paper", "controller": k} for k in ("fuzzy", "pd_g", "ctc_equal_peak")
    ]
    assert [r["controller"] for r in doc["rows"]] == ["ctc"]
    rows = list(csv.DictReader((out / "metrics.partial.csv").open()))
    assert [r["joint"] for r in rows] == ["1", "2", "3"]
    saved = SimulationResult.load(out / "result_paper_ctc.npz")
    assert saved.n_samples == 101
    assert sorted(p.name for p in out.iterdir()) == [
        "metrics.json",
        "metrics.partial.csv",
        "metrics.partial.json",
        "result_paper_ctc.npz",
    ]
    # the next complete run writes metrics.json and removes the stale partial files
    monkeypatch.setattr(Scenario, "run", real_run)
    assert cli.main(["compare", "--out", str(out), "--controllers", "ctc", "--no-plots",
                     "--t-final", "0.1", "-q"]) == 0  # fmt: skip
    done = json.loads((out / "metrics.json").read_text())
    assert done["partial"] is False and done["missing"] == []
    assert not (out / "metrics.partial.json").exists()
    assert not (out / "metrics.partial.csv").exists()


def test_ctrl_c_before_any_run_finished_writes_nothing(files, capsys, monkeypatch):
    def interrupt(self, controller, plant, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(Scenario, "run", interrupt)
    out = files / "cmp"
    assert cli.main(["compare", "--out", str(out), "--controllers", "ctc", *FAST]) == 130
    assert "interrupted: no run had finished; nothing written" in capsys.readouterr().err
    assert not (out / "metrics.json").exists()


@pytest.mark.slow  # a comparison and its figures: about 1.5 s
def test_ctrl_c_while_writing_figures_keeps_metrics_and_results(files, capsys, monkeypatch):
    real_save = cli._save_figure

    def save_once_then_interrupt(fig, path, dpi):
        if any(p.suffix == ".png" for p in path.parent.iterdir()):
            raise KeyboardInterrupt
        return real_save(fig, path, dpi)

    monkeypatch.setattr(cli, "_save_figure", save_once_then_interrupt)
    out = files / "cmp"
    argv = ["compare", "--out", str(out), "--controllers", "ctc", "--no-equal-peak"]
    assert cli.main([*argv, "--save-results", "--t-final", "0.1", "-q"]) == 130
    err = capsys.readouterr().err
    assert "interrupted while writing files (every run had finished)" in err
    assert "metrics.json, metrics.csv, result_paper_ctc.npz, figure3_paper.png" in err
    names = sorted(p.name for p in out.iterdir())
    assert names == ["figure3_paper.png", "metrics.csv", "metrics.json", "result_paper_ctc.npz"]
