"""Atomic writes: a failed overwrite leaves the earlier file byte for byte; bad paths are typed."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from puma_fuzzy._files import atomic_write, atomic_write_text, check_output_path
from puma_fuzzy.errors import InputError
from puma_fuzzy.results.result import ARRAY_FIELDS, SimulationResult


def _result(T=51, n=3, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 0.05, T)
    arrays = {name: rng.standard_normal((T, n)) for name in ARRAY_FIELDS[1:]}
    return SimulationResult(t=t, **arrays, meta={"controller": "ctc", "dt": 1e-3})


def _leftovers(directory):
    return sorted(p.name for p in directory.iterdir() if p.name.startswith("."))


def test_writer_failing_mid_write_keeps_the_earlier_file(tmp_path):
    target = tmp_path / "out.txt"
    target.write_bytes(b"earlier result\n")

    def writer(fh):
        fh.write(b"half of the new")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(OSError, match="No space left"):
        atomic_write(target, writer)
    assert target.read_bytes() == b"earlier result\n"
    assert _leftovers(tmp_path) == []
    # and a successful write replaces it, keeping the file's permissions
    target.chmod(0o640)
    atomic_write_text(target, "new\n")
    assert target.read_text() == "new\n"
    assert target.stat().st_mode & 0o777 == 0o640


def test_ctrl_c_during_a_write_keeps_the_earlier_file(tmp_path):
    target = tmp_path / "r.npz"
    _result(seed=1).save(target)
    before = target.read_bytes()

    def writer(fh):
        fh.write(b"PK\x03\x04 partial")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, writer)
    assert target.read_bytes() == before and _leftovers(tmp_path) == []


def _writers():
    """Every public writer of a result, a comparison and the viewer (path -> call)."""
    from puma_fuzzy.studies.compare import Comparison

    res = _result()
    cmp = Comparison(rows=(), results={}, equal_peak={}, scenarios={})
    return {
        "result.save": lambda p: res.save(p.with_suffix(".npz")),
        "result.to_csv": lambda p: res.to_csv(p.with_suffix(".csv")),
        "comparison.to_json": lambda p: cmp.to_json(p.with_suffix(".json")),
        "comparison.to_csv": lambda p: cmp.to_csv(p.with_suffix(".csv")),
    }


@pytest.mark.parametrize("name", list(_writers()))
def test_every_writer_is_atomic_on_a_full_disk(name, tmp_path, monkeypatch):
    write = _writers()[name]
    path = write(tmp_path / "target")
    path.write_bytes(b"the earlier file")

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)
    with pytest.raises(OSError, match="No space left on device"):
        write(tmp_path / "target")
    assert path.read_bytes() == b"the earlier file"
    assert _leftovers(tmp_path) == []


def test_file_size_limit_in_a_subprocess_keeps_the_earlier_result(tmp_path):
    """RLIMIT_FSIZE makes the write fail with EFBIG part way (a real full-disk stand-in)."""
    resource = pytest.importorskip("resource")
    del resource
    target = tmp_path / "run.npz"
    small = _result(T=11, seed=2)
    small.save(target)
    before = target.read_bytes()
    assert len(before) < 8192
    script = textwrap.dedent(
        f"""
        import resource, sys
        import numpy as np
        from puma_fuzzy.results.result import ARRAY_FIELDS, SimulationResult
        rng = np.random.default_rng(3)
        T = 20000  # about 2 MB compressed: far above the 8 kB limit
        big = SimulationResult(
            t=np.linspace(0, 1, T), **{{k: rng.standard_normal((T, 3)) for k in ARRAY_FIELDS[1:]}}
        )
        resource.setrlimit(resource.RLIMIT_FSIZE, (8192, 8192))
        try:
            big.save({str(target)!r})
        except OSError as exc:
            print("OSError", exc.errno)
            sys.exit(0)
        print("saved")
        """
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["OSError", str(errno.EFBIG)]
    assert target.read_bytes() == before
    assert _leftovers(tmp_path) == []
    back = SimulationResult.load(target)
    np.testing.assert_array_equal(back.q, small.q)


def test_output_paths_a_user_can_get_wrong(tmp_path):
    (tmp_path / "adir").mkdir()
    regular = tmp_path / "plain.txt"
    regular.write_text("x")
    res = _result()
    with pytest.raises(InputError, match=r"'.*adir' is a directory; give the path of a file"):
        check_output_path(tmp_path / "adir")
    with pytest.raises(InputError, match=r"lies under '.*plain.txt', which is a regular file"):
        res.save(regular / "sub" / "r.npz")
    with pytest.raises(InputError, match="is a directory"):
        res.to_csv(tmp_path / "adir")
    # missing parent directories are fine (created by the write, not by the check)
    assert check_output_path(tmp_path / "new" / "r.npz") == tmp_path / "new" / "r.npz"
    assert not (tmp_path / "new").exists()
    assert res.save(tmp_path / "new" / "r.npz").is_file()


def test_unwritable_directory_is_an_input_error(tmp_path):
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        target = locked / "r.npz"
    elif os.path.isdir("/sys/kernel"):
        target = "/sys/kernel/puma_fuzzy_r.npz"  # sysfs refuses new files even to root
    else:  # pragma: no cover
        pytest.skip("no unwritable directory available as root")
    with pytest.raises(InputError, match="is not writable"):
        check_output_path(target)
    with pytest.raises(InputError, match="is not writable"):
        _result().save(target)


def test_export_html_is_atomic_and_bounded(tmp_path, monkeypatch):
    pytest.importorskip("meshcat")
    from puma_fuzzy.errors import ConfigurationError
    from puma_fuzzy.viz.viewer import MAX_FRAMES, export_html

    res = _result(T=11)
    path = export_html(res, tmp_path / "a.html")
    path.write_bytes(b"earlier page")
    # fps=1e9 would record 5e7 frames (gigabytes): refused before anything is allocated
    with pytest.raises(
        ConfigurationError, match=rf"about 5e\+07 frames .* MAX_FRAMES={MAX_FRAMES}"
    ):
        export_html(res, path, fps=1e9)
    with pytest.raises(ConfigurationError, match="lower fps, raise speed"):
        export_html([res, res], path, fps=30, speed=1e-4)
    assert path.read_bytes() == b"earlier page"

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)
    with pytest.raises(OSError, match="No space left on device"):
        export_html(res, path)
    assert path.read_bytes() == b"earlier page"
    assert _leftovers(tmp_path) == []
