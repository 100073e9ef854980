"""The cache of compiled files cannot break a run: damaged files, no compiler, interrupts.

Each case runs in a fresh interpreter (``subprocess``) on a private copy of the session's
cache, so that a file that crashed the loader (SIGBUS on a truncated library) would show as
a dead child, not a dead test run, and so that what a process loaded or warned starts empty.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from puma_fuzzy.errors import ConfigurationError
from puma_fuzzy.model import native
from puma_fuzzy.model import native_cache as cache

pytestmark = pytest.mark.usefixtures("native_lib")

RUN = """
import warnings, json
import puma_fuzzy as pf
from puma_fuzzy.model import native
warnings.simplefilter("always")
with warnings.catch_warnings(record=True) as caught:
    robot = pf.load_puma()
    engines = [pf.simulate(robot, pf.classical_ctc(robot), "paper", 0.05, 1e-3,
                           progress=False).meta["plant_dynamics"] for _ in range(2)]
fallback = [str(w.message) for w in caught if issubclass(w.category, native.NativeFallbackWarning)]
path = native.library_path(robot.model)
print(json.dumps({"engines": engines, "warnings": fallback, "status": native.status(),
                  "whole": native.cache.damage(path) is None}))
"""


@pytest.fixture
def copied_cache(tmp_path, puma):
    """A private cache holding copies of the session's generator and Puma library."""
    root = tmp_path / "cache"
    root.mkdir()
    for src in (native.generator_path(), native.library_path(puma.model)):
        assert cache.damage(src) is None, src
        for f in (src, src.with_name(src.name + ".json")):
            shutil.copy2(f, root / f.name)
    return root


def run_child(code: str, root: Path, no_compiler: bool = False, timeout: float = 240):
    env = {**os.environ, "PUMA_FUZZY_CACHE_DIR": str(root)}
    env.pop("PUMA_FUZZY_NATIVE", None)
    if no_compiler:
        env["CXX"] = env["CC"] = str(root / "no-such-compiler")
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-3000:])  # -7: SIGBUS
    return proc


def child_report(root: Path, no_compiler: bool = False):
    proc = run_child(RUN, root, no_compiler)
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


def _damage(path: Path, how: str, other: Path | None = None) -> None:
    data = path.read_bytes()
    if how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "random":
        path.write_bytes(os.urandom(len(data)))
    elif how == "foreign":  # another structure's whole library, with its manifest
        assert other is not None
        shutil.copy2(other, path)
        shutil.copy2(other.with_name(other.name + ".json"), path.with_name(path.name + ".json"))
    elif how == "no_manifest":
        path.with_name(path.name + ".json").unlink()


@pytest.mark.slow
@pytest.mark.parametrize("how", ["truncated", "empty", "random", "foreign", "no_manifest"])
def test_a_damaged_library_is_never_loaded_and_is_rebuilt(copied_cache, puma, ur5, how):
    lib = copied_cache / native.library_path(puma.model).name
    other = native.library_path(ur5.model)
    if how == "foreign":
        native.dynamics_for(ur5.model)  # builds the UR5's library in the session cache
    _damage(lib, how, other)
    if how != "foreign":
        assert cache.damage(lib) is not None
    report, err = child_report(copied_cache)
    assert report["engines"] == ["generated", "generated"], err
    assert report["whole"] and report["warnings"] == []
    assert "rebuilding" in err  # it said what it did
    assert cache.damage(lib) is None


@pytest.mark.slow
def test_a_damaged_library_without_a_compiler_falls_back_and_says_so_once(copied_cache, puma):
    lib = copied_cache / native.library_path(puma.model).name
    _damage(lib, "truncated")
    report, _ = child_report(copied_cache, no_compiler=True)
    assert "generated" not in report["engines"] and len(set(report["engines"])) == 1
    assert len(report["warnings"]) == 1
    msg = report["warnings"][0]
    assert "10x slower" in msg and "apt-get install g++" in msg and "truncated" in msg
    assert not report["whole"]


@pytest.mark.slow
def test_a_built_library_works_without_a_compiler(copied_cache):
    report, err = child_report(copied_cache, no_compiler=True)
    assert report["engines"] == ["generated", "generated"], err
    assert report["warnings"] == [] and report["status"].startswith("generated dynamics ready")


def test_status_tells_the_truth(copied_cache, monkeypatch):
    monkeypatch.setenv("PUMA_FUZZY_CACHE_DIR", str(copied_cache))
    monkeypatch.delenv("PUMA_FUZZY_NATIVE", raising=False)
    gen = copied_cache / native.generator_path().name
    assert native.status().startswith("generated dynamics ready")
    _damage(gen, "truncated")
    status = native.status()
    assert status.startswith("generated dynamics damaged:") and "--force" in status
    assert not native.available() or cache.damage(gen) is not None
    gen.unlink()
    assert native.status().startswith("generated dynamics not built yet")


def test_built_files_are_readable_by_every_user(puma):
    for path in (native.generator_path(), native.library_path(puma.model)):
        mode = stat.S_IMODE(path.stat().st_mode)
        assert mode & 0o055 == 0o055, (path, oct(mode))  # group and others: read + execute
        man = stat.S_IMODE(path.with_name(path.name + ".json").stat().st_mode)
        assert man & 0o044 == 0o044, oct(man)


def test_the_key_holds_platform_python_and_versions(monkeypatch):
    import platform

    base = native._generator_base()
    for attr, value in (("machine", "riscv64"), ("system", "Darwin")):
        with monkeypatch.context() as mp:
            mp.setattr(platform, attr, lambda v=value: v)
            assert native._generator_base() != base, attr
    with monkeypatch.context() as mp:
        mp.setattr(native.pin, "__version__", "0.0.1")
        assert native._generator_base() != base
    meta = json.loads(Path(str(native.generator_path()) + ".json").read_text())
    assert meta["what"] == "generator" and meta["compiler"] and meta["casadi"]


CHILD_BUILD = """
import subprocess, sys
real = subprocess.Popen
class Spy(real):
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        if "-o" in a[0]:
            print(self.pid, flush=True)
subprocess.Popen = Spy
from puma_fuzzy.model import native
native.build_generator(force=True)
"""


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_an_interrupted_build_kills_its_compiler_and_leaves_nothing(copied_cache, sig):
    before = sorted(p.name for p in copied_cache.iterdir())
    env = {**os.environ, "PUMA_FUZZY_CACHE_DIR": str(copied_cache)}
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD_BUILD], env=env, stdout=subprocess.PIPE, text=True
    )
    try:
        pgid = int(child.stdout.readline())  # the compiler's process group (its own session)
        time.sleep(1.5)
        os.killpg(pgid, 0)  # compiling now
        child.send_signal(sig)
        child.wait(timeout=30)
    finally:
        child.kill()
    assert child.returncode != 0
    deadline = time.time() + 5
    while time.time() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    with pytest.raises(ProcessLookupError):
        os.killpg(pgid, 0)  # no cc1plus left compiling
    after = sorted(p.name for p in copied_cache.iterdir() if p.name != ".build.lock")
    assert after == [n for n in before if n != ".build.lock"]  # no temporary file or folder
    assert cache.damage(copied_cache / native.generator_path().name) is None  # old one kept


def test_a_stale_temporary_folder_is_swept(tmp_path):
    old = tmp_path / "build-old"
    old.mkdir()
    (old / "half.so").write_bytes(b"x")
    past = time.time() - 2 * cache.STALE_SECONDS
    os.utime(old, (past, past))
    fresh = tmp_path / "build-now"
    fresh.mkdir()
    cache._sweep(tmp_path)
    assert not old.exists() and fresh.exists()  # a build under way is left alone


def test_an_unwritable_cache_is_a_typed_error(tmp_path, monkeypatch, puma):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("PUMA_FUZZY_CACHE_DIR", str(blocker / "cache"))
    monkeypatch.setattr(native, "_FAILED", {})
    monkeypatch.setattr(native, "_LOADED", {})
    with pytest.raises(native.NativeBuildError, match="set PUMA_FUZZY_CACHE_DIR") as info:
        native.dynamics_for(puma.model)
    assert isinstance(info.value, ConfigurationError)


def test_no_compiler_is_named_with_the_fix(tmp_path, monkeypatch, puma):
    monkeypatch.setenv("PUMA_FUZZY_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CXX", str(tmp_path / "missing-c++"))
    monkeypatch.setattr(native, "_TOOLS", {})
    with pytest.raises(native.NativeBuildError, match="no C\\+\\+ compiler found.*apt-get"):
        native.build_generator()
    assert not native.available()
    assert "no C/C++ compiler" in native.status()


def test_build_force_rebuilds_both_files(copied_cache, monkeypatch, puma):
    """``build(force=True)`` (``puma-fuzzy build-native --force``) compiles both again."""
    monkeypatch.setenv("PUMA_FUZZY_CACHE_DIR", str(copied_cache))
    monkeypatch.setattr(native, "_LOADED", {})
    monkeypatch.setattr(native, "_FAILED", {})
    real_gen = native.generator_path()
    real_lib = copied_cache / native.library_path(puma.model).name
    saved = {p.name: p.read_bytes() for p in (real_gen, real_lib)}
    calls = []

    def fake(cmd, *, what, env=None, timeout=900):
        calls.append(what)
        out = Path(cmd[cmd.index("-o") + 1]) if "-o" in cmd else Path(cmd[-1])
        if what.startswith("compiling generator"):
            out.write_bytes(saved[real_gen.name])
        elif what == "compiling the generated dynamics":
            out.write_bytes(saved[real_lib.name])
        else:  # the generator writes C
            out.write_text("/* c */")
        return ""

    monkeypatch.setattr(cache, "run_tool", fake)
    stamp = json.loads(Path(str(real_gen) + ".json").read_text())["built"]
    time.sleep(1.1)
    native.build(force=True)
    assert calls == [
        "compiling generator.cpp",
        "generating the dynamics",
        "compiling the generated dynamics",
    ]
    assert json.loads(Path(str(real_gen) + ".json").read_text())["built"] != stamp
    assert cache.damage(real_gen) is None and cache.damage(real_lib) is None
    calls.clear()
    native.build()  # whole: nothing to do
    assert calls == []


def test_cli_build_native_reports_the_status(capsys):
    from puma_fuzzy import cli

    assert cli.main(["build-native"]) == 0
    out = capsys.readouterr().out
    assert "generated dynamics ready" in out


@pytest.mark.parametrize("stem", ["dyn", "pf_codegen"])
def test_find_without_a_compiler_takes_the_newest_whole_file(tmp_path, monkeypatch, stem):
    monkeypatch.setenv("PUMA_FUZZY_CACHE_DIR", str(tmp_path))

    def make(cc: str, data: bytes, t: float) -> Path:
        path = tmp_path / f"{stem}-base-{cc}"

        def produce(tmp: Path) -> Path:
            f = tmp / "f"
            f.write_bytes(cache.ELF_MAGIC + data)
            return f

        cache.publish(path, produce, {"what": "test"})
        os.utime(path, (t, t))
        return path

    now = time.time()
    older = make("aaaa", b"1", now - 100)
    newer = make("bbbb", b"2", now)
    assert cache.find(stem, "base", None) == newer
    _damage(newer, "truncated")
    assert cache.find(stem, "base", None) == older
    assert cache.find(stem, "base", "cccc").name == f"{stem}-base-cccc"
