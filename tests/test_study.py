"""`puma-fuzzy study --quick`: the report's numbers against independent recomputations."""

from __future__ import annotations

import json

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.cli import main
from puma_fuzzy.studies.study import QUICK, condition_sets

pytest.importorskip("optuna")
pytestmark = pytest.mark.slow

FAMILIES = ("fixed per joint", "fuzzy (paper's system)", "ramp schedule", "sliding mode")
SCHEDULED = FAMILIES[1:3]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    assert main(["study", "--quick", "--quiet", "--out", str(out)]) == 0
    return out, json.loads((out / "study.json").read_text())


def test_report_holds_every_family_set_and_figure(study):
    out, rep = study
    assert set(rep["sets"]) == {"nominal", "mismatch_noise"}
    for entry in rep["sets"].values():
        assert tuple(entry["families"]) == FAMILIES
        middle = QUICK.lambdas[len(QUICK.lambdas) // 2]
        for fam in entry["families"].values():
            plan = [(lam, QUICK.samplers[0]) for lam in QUICK.lambdas]
            plan += [(middle, smp) for smp in QUICK.samplers[1:]]
            assert [(r["lambda"], r["sampler"]) for r in fam["runs"]] == plan
            budget = -(-QUICK.n_trials // QUICK.batch_size) * QUICK.batch_size
            assert all(len(r["trials"]) == budget for r in fam["runs"])
    for name in ("front_nominal_variation_rate", "front_mismatch_noise_variation_rate",
                 "front_mismatch_noise_noise_torque", "held_out"):  # fmt: skip
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_every_family_starts_from_the_classical_ctc(study):
    _, rep = study
    for entry in rep["sets"].values():
        first = {f: d["runs"][0]["trials"][0]["params"] for f, d in entry["families"].items()}
        assert first["fixed per joint"] == {"Kp": [300.0] * 3, "Kv": [35.0] * 3}
        assert first["sliding mode"] == {"lam": [15.0] * 3, "k": [200.0] * 3, "phi": [10.0] * 3}
        for fam in SCHEDULED:
            p = first[fam]
            assert p["Kp_min"] == [300.0] * 3 and p["Kp_ratio"] == [1.0] * 3
            assert p["Kv_min"] == [35.0] * 3 and p["Kv_ratio"] == [1.0] * 3
        # the same candidate costs the same in every family (a schedule with ratios 1 is fixed)
        values = {d["runs"][0]["trials"][0]["value"] for d in entry["families"].values()}
        assert max(values) - min(values) <= 1e-9 * max(values)


def test_held_out_cost_of_the_fixed_winner_recomputed_with_simulate(study):
    _, rep = study
    entry = rep["sets"]["nominal"]
    run = [r for r in entry["families"]["fixed per joint"]["runs"] if r["held_out"]][-1]
    Kp, Kv = (np.array(run["best_params"][k]) for k in ("Kp", "Kv"))
    robot = pf.load_puma()
    _, held = condition_sets(robot, QUICK)["nominal"]
    ctrl = pf.classical_ctc(robot, Kp=Kp, Kv=Kv, torque_limit="urdf")
    lam = run["lambda"]
    scales = entry["scales"]
    for j in range(held.n_conditions):
        sim = pf.simulate(robot, ctrl, held.trajectory, held.t_final, held.dt, q0=held.q0[j],
                          control="zoh", control_dt=QUICK.control_dt)  # fmt: skip
        e = sim.q_d - sim.q
        ise = np.trapezoid(e**2, sim.t, axis=0).sum()
        rate = np.abs(np.diff(sim.tau, axis=0)).sum() / held.t_final
        cost = ise / scales["ise"] + lam * rate / scales["variation_rate"]
        assert run["held_out"]["cost"][j] == pytest.approx(cost, rel=1e-9)
        # the untuned paper fuzzy CTC of the report is pf.fuzzy_ctc
        paper = pf.simulate(robot, pf.fuzzy_ctc(robot, torque_limit="urdf"), held.trajectory,
                            held.t_final, held.dt, q0=held.q0[j], control="zoh",
                            control_dt=QUICK.control_dt)  # fmt: skip
        e = paper.q_d - paper.q
        ise = np.trapezoid(e**2, paper.t, axis=0).sum()
        rate = np.abs(np.diff(paper.tau, axis=0)).sum() / held.t_final
        cost = ise / scales["ise"] + lam * rate / scales["variation_rate"]
        assert entry["paper_fuzzy_held_out"]["cost"][j] == pytest.approx(cost, rel=1e-9)


def test_paired_numbers_and_verdicts_follow_from_the_held_out_costs(study):
    _, rep = study
    for set_name, entry in rep["sets"].items():
        for fam in FAMILIES[1:]:
            signs = []
            for sampler in QUICK.samplers:
                held = entry["held_out"][sampler]
                base = np.array(held["fixed per joint"]["cost"])
                p = entry["paired_vs_fixed"][fam][sampler]["cost"]
                d = np.array(held[fam]["cost"]) - base
                assert p["mean"] == pytest.approx(d.mean())
                assert p["low"] <= p["mean"] <= p["high"]
                signs.append(-1 if p["high"] < 0 else 1 if p["low"] > 0 else 0)
            word = "no consistent difference"
            if all(x == -1 for x in signs):
                word = "better"
            elif all(x == 1 for x in signs):
                word = "worse"
            line = next(v for v in rep["verdicts"] if v.startswith(f"[{set_name}] {fam}"))
            assert line.endswith(": " + word)
    assert rep["verdict"]


def test_fronts_are_nondominated_and_feasible(study):
    _, rep = study
    for entry in rep["sets"].values():
        for data in entry["families"].values():
            trials = [t for r in data["runs"] for t in r["trials"] if t["feasible"]]
            for key, y in (("front_variation", "variation_rate"), ("front_noise", "noise_torque")):
                front = data[key]
                xs = [p["ise"] for p in front]
                ys = [p[y] for p in front]
                assert xs == sorted(xs) and ys == sorted(ys, reverse=True)
                for t in trials:  # no trial dominates a front point
                    a, b = t["terms"]["ise"], t["terms"][y]
                    assert not any(a < x and b < yy for x, yy in zip(xs, ys, strict=True))


def test_measurement_adds_torque_only_where_it_is_imperfect(study):
    _, rep = study
    nom = [
        t
        for d in rep["sets"]["nominal"]["families"].values()
        for r in d["runs"]
        for t in r["trials"]
    ]
    mis = [t for d in rep["sets"]["mismatch_noise"]["families"].values() for r in d["runs"]
           for t in r["trials"] if t["feasible"]]  # fmt: skip
    assert all(t["terms"]["noise_torque"] == 0.0 for t in nom)
    assert all(t["terms"]["noise_torque"] > 0.0 for t in mis)


def test_study_refuses_a_file_as_out(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["study", "--quick", "--out", str(f)]) == 2
    assert "is a regular file" in capsys.readouterr().err
    assert main(["study", "--quick", "--trials", "0", "--out", str(tmp_path / "d")]) == 2
