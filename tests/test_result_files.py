"""Saved results: corrupt, truncated, foreign-version files give InputError naming the file."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from puma_fuzzy.errors import InputError
from puma_fuzzy.results.result import ARRAY_FIELDS, FORMAT_VERSION, SimulationResult


def _result(T=21, n=3):
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 0.02, T)
    arrays = {name: rng.standard_normal((T, n)) for name in ARRAY_FIELDS[1:]}
    return SimulationResult(t=t, **arrays, meta={"controller": "ctc", "dt": 1e-3})


_GOOD = _result()
_buf = io.BytesIO()
np.savez_compressed(
    _buf,
    meta=np.array('{"controller": "ctc", "dt": 0.001}'),
    format_version=np.array(FORMAT_VERSION),
    **{k: getattr(_GOOD, k) for k in ARRAY_FIELDS},
)
_BYTES = _buf.getvalue()


def _rezip(path, members):
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)


def _npy(arr):
    b = io.BytesIO()
    np.save(b, arr, allow_pickle=False)
    return b.getvalue()


def test_save_records_the_format_version(tmp_path):
    p = _GOOD.save(tmp_path / "r.npz")
    with np.load(p) as data:
        assert int(data["format_version"]) == FORMAT_VERSION == 1


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"", r"cannot read '.*bad.npz' as a SimulationResult npz \(truncated or corrupted\?\)"),
        (_BYTES[: len(_BYTES) // 2], r"cannot read '.*bad.npz'.*truncated"),
        (_BYTES[:-30], r"cannot read '.*bad.npz'"),
        (b"PK\x03\x04" + b"\x00" * 40, r"cannot read '.*bad.npz'"),
    ],
    ids=["empty", "half", "tail-cut", "zip-magic-only"],
)
def test_truncated_or_empty_files(tmp_path, content, match):
    (tmp_path / "bad.npz").write_bytes(content)
    with pytest.raises(InputError, match=match):
        SimulationResult.load(tmp_path / "bad.npz")


def test_wrong_members_versions_and_directories(tmp_path):
    good = {f"{k}.npy": _npy(getattr(_GOOD, k)) for k in ARRAY_FIELDS}
    good["meta.npy"] = _npy(np.array("{}"))
    p = tmp_path / "r.npz"

    _rezip(p, {**good, "format_version.npy": _npy(np.array(2))})
    with pytest.raises(
        InputError, match=r"saved in SimulationResult format version 2; .*reads ver"
    ):
        SimulationResult.load(p)
    _rezip(p, {**good, "q.npy": _npy(np.array(["a", "b"]))})
    with pytest.raises(InputError, match=r"member 'q.npy' must be a float64 array; got dtype <U1"):
        SimulationResult.load(p)
    _rezip(p, {**good, "meta.npy": _npy(np.array("[1, 2]"))})
    with pytest.raises(InputError, match="its meta must be a JSON object; got list"):
        SimulationResult.load(p)
    _rezip(p, {**good, "meta.npy": _npy(np.array("{not json"))})
    with pytest.raises(InputError, match="its meta is not valid JSON"):
        SimulationResult.load(p)
    _rezip(p, {**good, "tau.npy": _npy(np.zeros((3, 3)))})
    with pytest.raises(
        InputError, match=r"holds inconsistent arrays: tau must have shape \(21, 3\)"
    ):
        SimulationResult.load(p)
    header_lies = bytearray(good["q.npy"])
    i = header_lies.index(b"(21, 3)")
    header_lies[i : i + 7] = b"(91, 3)"
    _rezip(p, {**good, "q.npy": bytes(header_lies)})
    with pytest.raises(InputError, match=r"declares shape \(91, 3\) .* the file is corrupted"):
        SimulationResult.load(p)
    # a file from before the version field (same layout) still loads
    _rezip(p, good)
    np.testing.assert_array_equal(SimulationResult.load(p).tau, _GOOD.tau)
    with pytest.raises(InputError, match="is a directory; give a .npz"):
        SimulationResult.load(tmp_path)


_mutation = st.one_of(
    st.tuples(st.just("truncate"), st.integers(0, len(_BYTES) - 1), st.just(0)),
    st.tuples(st.just("flip"), st.integers(0, len(_BYTES) - 1), st.integers(0, 7)),
    st.tuples(st.just("set"), st.integers(0, len(_BYTES) - 1), st.integers(0, 255)),
)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(mutations=st.lists(_mutation, min_size=1, max_size=3))
def test_mutated_bytes_load_equal_or_raise_input_error(tmp_path, mutations):
    data = bytearray(_BYTES)
    for op, pos, arg in mutations:
        if op == "truncate":
            data = data[: min(pos, len(data))]
        elif pos < len(data):
            data[pos] = data[pos] ^ (1 << arg) if op == "flip" else arg
    p = tmp_path / "mutated.npz"
    p.write_bytes(bytes(data))
    try:
        back = SimulationResult.load(p)
    except InputError as exc:
        assert "mutated.npz" in str(exc)
        return
    for name in ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(back, name), getattr(_GOOD, name))
    assert back.meta == _GOOD.meta
