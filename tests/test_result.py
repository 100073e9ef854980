import csv
import json

import numpy as np
import pytest

from puma_fuzzy.errors import InputError, MissingDependencyError
from puma_fuzzy.results.result import ARRAY_FIELDS, SimulationResult


def _result(rng, T=51, n=3):
    t = np.linspace(0.0, 0.05, T)
    arrays = {name: rng.standard_normal((T, n)) for name in ARRAY_FIELDS[1:]}
    arrays["e"] = arrays["q_d"] - arrays["q"]
    return SimulationResult(
        t=t, **arrays, meta={"controller": "ctc", "dt": 1e-3, "joint_names": ["a", "b", "c"][:n]}
    )


def test_arrays_read_only_and_views(rng):
    r = _result(rng)
    with pytest.raises(ValueError):
        r.q[0, 0] = 1.0
    np.testing.assert_array_equal(r.edot, r.v_d - r.v)
    assert r.n_joints == 3 and r.n_samples == 51 and r.dt == 1e-3
    assert r.joint_names == ["a", "b", "c"]
    h = r.head(10)
    assert h.n_samples == 10
    np.testing.assert_array_equal(h.tau, r.tau[:10])


def test_save_load_round_trip_bit_for_bit(rng, tmp_path):
    r = _result(rng)
    p = r.save(tmp_path / "run")
    assert p.suffix == ".npz"
    back = SimulationResult.load(p)
    for name in ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
    assert back.meta == r.meta


def test_csv_matches_arrays(rng, tmp_path):
    r = _result(rng, T=5, n=2)
    p = r.to_csv(tmp_path / "run.csv")
    rows = list(csv.reader(p.open()))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    assert header[:3] == ["t", "q_1", "q_2"] and "Kv_2" in header
    assert body.shape == (5, 1 + 2 * (len(ARRAY_FIELDS) - 1))
    np.testing.assert_array_equal(body[:, header.index("tau_2")], r.tau[:, 1])
    np.testing.assert_array_equal(body[:, 0], r.t)


def test_dataframe_or_clear_error(rng):
    r = _result(rng)
    try:
        import pandas  # noqa: F401
    except ImportError:
        with pytest.raises(MissingDependencyError, match="pip install pandas"):
            r.to_dataframe()
    else:
        df = r.to_dataframe()
        np.testing.assert_array_equal(df["q_1"].to_numpy(), r.q[:, 0])


def test_shape_mismatch_and_bad_files(rng, tmp_path):
    t = np.linspace(0, 1, 4)
    z = np.zeros((4, 2))
    with pytest.raises(InputError, match=r"tau must have shape \(4, 2\) to match t; got \(3, 2\)"):
        SimulationResult(
            t=t, q=z, v=z, a=z, q_d=z, v_d=z, a_d=z, e=z, tau=z[:3], tau_ext=z, Kp=z, Kv=z
        )
    with pytest.raises(InputError, match="no result file at"):
        SimulationResult.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InputError, match="is not a saved SimulationResult: missing"):
        SimulationResult.load(tmp_path / "other.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(InputError, match="cannot read"):
        SimulationResult.load(tmp_path / "junk.npz")


def test_meta_with_numpy_values_is_json(rng, tmp_path):
    r = _result(rng)
    r2 = SimulationResult(
        **{k: getattr(r, k) for k in ARRAY_FIELDS},
        meta={"Kp": np.array([1.0, 2.0]), "dt": np.float64(1e-3)},
    )
    back = SimulationResult.load(r2.save(tmp_path / "m.npz"))
    assert back.meta == {"Kp": [1.0, 2.0], "dt": 1e-3}
    json.dumps(back.meta)
