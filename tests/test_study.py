"""`puma-fuzzy study --quick`: the report's numbers against independent recomputations."""

from __future__ import annotations

import json

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy.cli import main
from puma_fuzzy.studies.study import ARMS, QUICK, condition_sets, outcome, sweep_conditions

pytest.importorskip("optuna")
pytestmark = pytest.mark.slow

FAMILIES = ("fixed per joint", "fuzzy (paper's system)", "ramp schedule", "sliding mode")
SCHEDULED = FAMILIES[1:3]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    assert main(["study", "--quick", "--quiet", "--out", str(out)]) == 0
    return out, json.loads((out / "study.json").read_text())


def _sets(rep):
    """(arm, set name, entry) of every condition set of every arm."""
    return [(a, k, e) for a, r in rep["arms"].items() for k, e in r["sets"].items()]


def test_report_holds_every_family_set_and_figure(study):
    out, rep = study
    assert tuple(rep["arms"]) == QUICK.arms == ("puma", "ur5")
    assert [rep["arms"][a]["n_joints"] for a in QUICK.arms] == [3, 6]
    for arm in rep["arms"].values():
        assert set(arm["sets"]) == {"nominal", "mismatch_noise"}
    for _, _, entry in _sets(rep):
        assert tuple(entry["families"]) == FAMILIES
        middle = QUICK.lambdas[len(QUICK.lambdas) // 2]
        for fam in entry["families"].values():
            plan = [(lam, QUICK.samplers[0]) for lam in QUICK.lambdas]
            plan += [(middle, smp) for smp in QUICK.samplers[1:]]
            assert [(r["lambda"], r["sampler"]) for r in fam["runs"]] == plan
            budget = -(-QUICK.n_trials // QUICK.batch_size) * QUICK.batch_size
            assert all(len(r["trials"]) == budget for r in fam["runs"])
    names = [f"{arm}_{name}" for arm in QUICK.arms
             for name in ("front_nominal_variation_rate", "front_mismatch_noise_variation_rate",
                          "front_mismatch_noise_noise_torque", "held_out")]  # fmt: skip
    for name in [*names, "convergence", "sweep"]:
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_every_family_starts_from_the_classical_ctc(study):
    _, rep = study
    for arm, _, entry in _sets(rep):
        n = rep["arms"][arm]["n_joints"]
        first = {f: d["runs"][0]["trials"][0]["params"] for f, d in entry["families"].items()}
        assert first["fixed per joint"] == {"Kp": [300.0] * n, "Kv": [35.0] * n}
        assert first["sliding mode"] == {"lam": [15.0] * n, "k": [200.0] * n, "phi": [10.0] * n}
        for fam in SCHEDULED:
            p = first[fam]
            assert p["Kp_min"] == [300.0] * n and p["Kp_ratio"] == [1.0] * n
            assert p["Kv_min"] == [35.0] * n and p["Kv_ratio"] == [1.0] * n
        # the same candidate costs the same in every family (a schedule with ratios 1 is fixed)
        values = {d["runs"][0]["trials"][0]["value"] for d in entry["families"].values()}
        assert max(values) - min(values) <= 1e-9 * max(values)


def test_held_out_cost_of_the_fixed_winner_recomputed_with_simulate(study):
    _, rep = study
    entry = rep["arms"]["puma"]["sets"]["nominal"]
    run = [r for r in entry["families"]["fixed per joint"]["runs"] if r["held_out"]][-1]
    Kp, Kv = (np.array(run["best_params"][k]) for k in ("Kp", "Kv"))
    robot = pf.load_puma()
    _, helds = condition_sets(robot, QUICK)["nominal"]
    # 2 references x 2 held_out_plants random starts, in that order
    assert [h.n_conditions for h in helds] == [2 * QUICK.held_out_plants] * 2
    assert len(run["held_out"]["cost"]) == 4 * QUICK.held_out_plants
    held = helds[1]  # the second reference: never tuned on
    offset = helds[0].n_conditions
    ctrl = pf.classical_ctc(robot, Kp=Kp, Kv=Kv, torque_limit="urdf")
    lam = run["lambda"]
    scales = entry["scales"]
    for j in (0, held.n_conditions - 1):
        sim = pf.simulate(robot, ctrl, held.trajectory, held.t_final, held.dt, q0=held.q0[j],
                          control="zoh", control_dt=QUICK.control_dt)  # fmt: skip
        e = sim.q_d - sim.q
        ise = np.trapezoid(e**2, sim.t, axis=0).sum()
        rate = np.abs(np.diff(sim.tau, axis=0)).sum() / held.t_final
        cost = ise / scales["ise"] + lam * rate / scales["variation_rate"]
        assert run["held_out"]["cost"][offset + j] == pytest.approx(cost, rel=1e-9)
        # the untuned paper fuzzy CTC of the report is pf.fuzzy_ctc
        paper = pf.simulate(robot, pf.fuzzy_ctc(robot, torque_limit="urdf"), held.trajectory,
                            held.t_final, held.dt, q0=held.q0[j], control="zoh",
                            control_dt=QUICK.control_dt)  # fmt: skip
        e = paper.q_d - paper.q
        ise = np.trapezoid(e**2, paper.t, axis=0).sum()
        rate = np.abs(np.diff(paper.tau, axis=0)).sum() / held.t_final
        cost = ise / scales["ise"] + lam * rate / scales["variation_rate"]
        assert entry["paper_fuzzy_held_out"]["cost"][offset + j] == pytest.approx(cost, rel=1e-9)


def test_paired_numbers_and_verdicts_follow_from_the_held_out_costs(study):
    _, rep = study
    for arm, set_name, entry in _sets(rep):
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
            lows = [entry["paired_vs_fixed"][fam][smp]["cost"]["low"] for smp in QUICK.samplers]
            highs = [entry["paired_vs_fixed"][fam][smp]["cost"]["high"] for smp in QUICK.samplers]
            disjoint = max(lows) > min(highs)
            if all(x == -1 for x in signs):
                word = "better"
            elif all(x == 1 for x in signs):
                word = "worse"
            elif disjoint:
                word = "undecided"
            if disjoint and word in ("better", "worse"):
                word += " (the samplers disagree on the size: their intervals do not overlap)"
            line = next(v for v in rep["verdicts"] if v.startswith(f"[{arm} {set_name}] {fam}"))
            assert line.endswith(": " + word)
    assert rep["verdict"]


def test_fronts_are_nondominated_and_feasible(study):
    _, rep = study
    for _, _, entry in _sets(rep):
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
    sets = [a["sets"] for a in rep["arms"].values()]
    nom = [t for x in sets for d in x["nominal"]["families"].values() for r in d["runs"]
           for t in r["trials"]]  # fmt: skip
    mis = [t for x in sets for d in x["mismatch_noise"]["families"].values() for r in d["runs"]
           for t in r["trials"] if t["feasible"]]  # fmt: skip
    assert all(t["terms"]["noise_torque"] == 0.0 for t in nom)
    assert all(t["terms"]["noise_torque"] > 0.0 for t in mis)


def test_study_refuses_a_file_as_out(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["study", "--quick", "--out", str(f)]) == 2
    assert "is a regular file" in capsys.readouterr().err
    assert main(["study", "--quick", "--trials", "0", "--out", str(tmp_path / "d")]) == 2


def test_convergence_is_the_running_best_of_the_logged_trials(study):
    _, rep = study
    B = QUICK.batch_size
    middle = QUICK.lambdas[len(QUICK.lambdas) // 2]
    for _, _, entry in _sets(rep):
        for fam, data in entry["families"].items():
            for smp in QUICK.samplers:
                run = next(r for r in data["runs"] if r["lambda"] == middle and r["sampler"] == smp)
                vals = [t["value"] if t["feasible"] else np.inf for t in run["trials"]]
                expected = [min(vals[: (i + 1) * B]) for i in range(len(vals) // B)]
                assert entry["convergence"][fam][smp] == expected
                assert expected[-1] == pytest.approx(run["best_value"])


def test_sampler_pairs_are_the_paired_difference_of_the_two_winners(study):
    _, rep = study
    a, b = QUICK.samplers
    for _, _, entry in _sets(rep):
        for fam in FAMILIES:
            d = np.array(entry["held_out"][a][fam]["cost"]) - np.array(
                entry["held_out"][b][fam]["cost"]
            )
            p = entry["paired_samplers"][fam]
            assert p["mean"] == pytest.approx(d.mean(), abs=1e-12 * (1 + np.abs(d).max()))
            assert p["n"] == d.size


def test_sweep_holds_every_factor_and_its_conditions_are_what_they_say(study):
    _, rep = study
    from puma_fuzzy.studies.study import SWEEP

    for arm in QUICK.arms:
        sw = rep["arms"][arm]["sweep"]
        assert list(sw["factors"]) == list(SWEEP)
        for factor, values in SWEEP.items():
            pts = sw["factors"][factor]
            assert [p["value"] for p in pts] == list(values)
            for p in pts:
                for key in ("schedule_vs_fixed", "sliding_mode_vs_fixed"):
                    assert p[key]["low"] <= p[key]["mean"] <= p[key]["high"]
                    assert p[key]["n"] == 2 * max(1, QUICK.sweep_plants)
    puma = pf.load_puma()
    coarse = sweep_conditions(puma, QUICK, "counts_per_rev", 2.0**12)
    assert coarse.loop["sensor"].counts_per_rev == 4096
    nominal_plants = sweep_conditions(puma, QUICK, "mismatch", 0.0)
    m0 = [float(np.sum([i.mass for i in p.model.inertias])) for p in nominal_plants.plants]
    assert np.allclose(m0, float(np.sum([i.mass for i in puma.model.inertias])))
    with pytest.raises(pf.errors.ConfigurationError, match="factor must be one of"):
        sweep_conditions(puma, QUICK, "payload", 1.0)


def test_the_ur5_arm_has_its_own_references_starts_and_limits():
    ur5 = pf.load_robot("ur5")
    arm = ARMS["ur5"]
    sets = condition_sets(ur5, QUICK, "ur5")
    cond, helds = sets["mismatch_noise"]
    assert cond.q0.shape[1] == 6 and cond.trajectory is arm.trajectory
    assert [h.trajectory for h in helds] == [arm.trajectory, arm.held_out_trajectory]
    qd0 = arm.trajectory(0.0)[0]
    e0 = np.tile(np.deg2rad(np.array(arm.errors_deg)), (QUICK.n_plants, 1))
    np.testing.assert_allclose(qd0 - cond.q0, e0, atol=1e-15)
    q, _, _ = arm.held_out_trajectory(np.linspace(0, QUICK.held_out_t_final, 200))
    assert (q > ur5.q_min).all() and (q < ur5.q_max).all()
    pendulum = pf.load_robot("double_pendulum")
    with pytest.raises(pf.errors.ConfigurationError, match="no study arm .* 2-joint robot"):
        condition_sets(pendulum, QUICK)


@pytest.mark.parametrize(
    ("intervals", "word"),
    [
        ([(-3.0, -2.0), (-2.5, -1.0)], "better"),
        ([(-3.0, -2.0), (-1.5, -1.0)], "better"),  # disjoint, but the same direction
        ([(1.0, 2.0), (0.5, 3.0)], "worse"),
        ([(-3.0, -2.0), (-1.0, 0.5)], "undecided"),  # disjoint, not the same direction
        ([(-3.0, -1.0), (-1.5, 0.5)], "no consistent difference"),
        ([(-3.0, -1.0), (0.5, 2.0)], "undecided"),
    ],
)
def test_outcome_reads_the_intervals(intervals, word):
    by = {f"s{i}": {"cost": {"low": lo, "high": hi}} for i, (lo, hi) in enumerate(intervals)}
    assert outcome(by) == word
