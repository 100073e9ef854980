"""Every JSON file the toolkit writes is strict JSON (NaN, inf as null); compare's partial file.

Strictness is proved by parsing with ``parse_constant`` raising: Python's ``json`` would
otherwise accept the bare words ``NaN`` and ``Infinity`` that strict parsers reject.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

import puma_fuzzy as pf
from puma_fuzzy._json import dumps
from puma_fuzzy.results.result import SimulationResult
from puma_fuzzy.sim.scenarios import Scenario, get_scenario
from puma_fuzzy.studies.compare import compare


def _strict(text: str):
    def refuse(word):
        raise AssertionError(f"non-strict JSON constant {word!r}")

    return json.loads(text, parse_constant=refuse)


def test_dumps_writes_every_non_finite_number_as_null():
    doc = {
        "a": float("nan"),
        "b": [1.0, float("inf"), -float("inf")],
        "c": np.array([np.nan, 2.0]),
        "d": np.float64("inf"),
        "e": (np.int64(3), True, None, "x"),
    }
    assert _strict(dumps(doc)) == {
        "a": None,
        "b": [1.0, None, None],
        "c": [None, 2.0],
        "d": None,
        "e": [3, True, None, "x"],
    }
    with pytest.raises(TypeError, match="not JSON serializable"):
        dumps({"x": object()})
    assert _strict(dumps({"x": object()}, default=lambda o: float("nan"))) == {"x": None}


def _short() -> Scenario:
    return dataclasses.replace(get_scenario("paper"), t_final=0.1, transient=0.05)


@pytest.fixture(scope="module")
def short_comparison():
    """0.1 s runs: the error never settles to 0.1 deg (settling time inf)."""
    return compare([_short()], ["ctc", "fuzzy"], equal_peak=False)


def test_compare_json_is_strict_and_marks_never_settled_as_null(short_comparison, tmp_path):
    row = short_comparison.rows[0]
    assert np.isinf(row.metrics.settling_time).any()
    doc = _strict(short_comparison.to_json(tmp_path / "m.json").read_text())
    assert doc["partial"] is False and doc["missing"] == []
    got = doc["rows"][0]["settling_time"]
    want = [None if math.isinf(x) else x for x in row.metrics.settling_time]
    assert got == want


def test_an_interrupted_compare_lists_the_missing_runs(monkeypatch):
    real_run = Scenario.run
    calls = []

    def run_then_interrupt(self, controller, plant, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_run(self, controller, plant, **kw)

    sc = _short()
    monkeypatch.setattr(Scenario, "run", run_then_interrupt)
    with pytest.raises(KeyboardInterrupt) as err:
        compare([sc], ["ctc", "fuzzy", "pd_g"])
    part = err.value.partial
    assert part.partial and [r.controller for r in part.rows] == ["ctc"]
    assert part.missing == (("paper", "fuzzy"), ("paper", "pd_g"), ("paper", "ctc_equal_peak"))
    assert err.value.planned == 4


def test_result_meta_with_nan_saves_as_strict_json(tmp_path, puma):
    res = pf.simulate(puma, pf.classical_ctc(puma), "paper", t_final=0.01, dt=1e-3)
    res = dataclasses.replace(res, meta={**res.meta, "odd": math.nan, "never": [math.inf, 1.0]})
    back = SimulationResult.load(res.save(tmp_path / "r.npz"))
    assert back.meta["odd"] is None and back.meta["never"] == [None, 1.0]


def test_tuning_result_json_is_strict(puma, tmp_path):
    pytest.importorskip("optuna")
    from puma_fuzzy.studies.conditions import Conditions
    from puma_fuzzy.studies.families import FixedGains, Param

    fam = FixedGains(Kv=Param(5.0, 80.0, log=True), Kp=Param(50.0, 2000.0, log=True))
    res = pf.tune(fam, puma, Conditions.make(puma, t_final=0.05), n_trials=4, batch_size=4)
    doc = _strict(res.save_json(tmp_path / "t.json").read_text())
    assert len(doc["trials"]) == 4
