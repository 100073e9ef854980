"""Compiled files in a cache that cannot break a run: keyed, checked before use, built atomically.

Each cached file ``NAME`` has a manifest ``NAME.json`` beside it: its size, its SHA-256, the
fields of its key and the compiler that made it. A file is used only when its manifest
exists and matches it, and it starts with the ELF magic, so a truncated, empty, foreign or
half-written file is never loaded (loading a truncated shared library kills the process with
SIGBUS). Built files are written into a private temporary folder of the cache, made readable
by every user (0755), hashed, then moved in place with ``os.replace``, the manifest last;
concurrent builders wait on a file lock. A compiler runs in its own process group: Ctrl-C or
SIGTERM during a build kills that whole group and removes the temporary folder.

Keys: ``base`` (everything but the compiler: platform, architecture, Python, pin and casadi
versions, the source, the robot's structure) and ``cc`` (the compiler's ``--version`` line).
A file is looked up by both; with no compiler on PATH, by ``base`` alone (a built file works
without a compiler).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from ..errors import ConfigurationError

__all__ = [
    "BuildInterrupted",
    "NativeBuildError",
    "cache_dir",
    "damage",
    "find",
    "key",
    "publish",
    "run_tool",
]

ELF_MAGIC = b"\x7fELF"
STALE_SECONDS = 3600.0  # a temporary build folder older than this was left by a killed build


class NativeBuildError(ConfigurationError):
    """A compiled file could not be built (no compiler, no headers, a compile error)."""


class BuildInterrupted(NativeBuildError):
    """A build was stopped by Ctrl-C or SIGTERM; its compiler was killed, nothing was left."""


def cache_dir() -> Path:
    """Where compiled files live: ``$PUMA_FUZZY_CACHE_DIR`` or ``~/.cache/puma_fuzzy``."""
    env = os.environ.get("PUMA_FUZZY_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "puma_fuzzy"


def key(*fields: str) -> str:
    """Return a 16-hex-digit key of the fields (SHA-256)."""
    return hashlib.sha256("\n".join(fields).encode()).hexdigest()[:16]


def _manifest(path: Path) -> Path:
    return path.with_name(path.name + ".json")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def damage(path: Path) -> str | None:
    """Why ``path`` must not be loaded or run (None when it is whole and ours).

    Checks the manifest, the size, the ELF magic and the SHA-256, in that order, without
    mapping the file.
    """
    man = _manifest(path)
    if not path.is_file():
        return f"{path} is missing"
    if not man.is_file():
        return f"{path} has no manifest {man.name} (an interrupted or foreign build)"
    try:
        meta = json.loads(man.read_text())
        size, digest = int(meta["size"]), str(meta["sha256"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"its manifest {man} is unreadable ({exc})"
    actual = path.stat().st_size
    if actual != size:
        return f"{path} has {actual} bytes, its manifest says {size} (truncated or replaced)"
    with open(path, "rb") as f:
        if f.read(4) != ELF_MAGIC:
            return f"{path} is not a compiled file (no ELF header)"
    if _sha256(path) != digest:
        return f"{path} does not match the SHA-256 of its manifest (damaged or replaced)"
    return None


def find(stem: str, base: str, cc: str | None, suffix: str = "") -> Path:
    """Return the path of ``stem-base-cc``; with ``cc=None``, the newest whole file of ``base``.

    With no compiler known and no whole file: the newest damaged one (for its reason), else
    a path (``cc`` "none") that does not exist.
    """
    root = cache_dir()
    if cc is not None:
        return root / f"{stem}-{base}-{cc}{suffix}"
    candidates = sorted(
        root.glob(f"{stem}-{base}-*{suffix}"), key=lambda p: p.stat().st_mtime, reverse=True
    )
    files = [c for c in candidates if not c.name.endswith(".json")]
    for c in files:
        if damage(c) is None:
            return c
    return files[0] if files else root / f"{stem}-{base}-none{suffix}"


@contextlib.contextmanager
def _lock(root: Path) -> Iterator[None]:
    with open(root / ".build.lock", "w") as lock:
        try:
            import fcntl

            fcntl.flock(lock, fcntl.LOCK_EX)
        except ImportError:  # pragma: no cover - not POSIX: no lock
            pass
        yield


def _sweep(root: Path) -> None:
    """Remove temporary build folders left by builds that were killed (SIGKILL, power loss)."""
    now = time.time()
    for d in root.glob("build-*"):
        with contextlib.suppress(OSError):
            if d.is_dir() and now - d.stat().st_mtime > STALE_SECONDS:
                shutil.rmtree(d, ignore_errors=True)


def publish(
    path: Path, produce: Callable[[Path], Path], meta: dict[str, Any], *, force: bool = False
) -> Path:
    """Build ``path`` with ``produce(tmpdir) -> file`` unless a whole one exists; return it.

    One process builds, concurrent ones wait and then use its file. The file is made
    readable and executable by every user, hashed, moved in place, and its manifest written
    last. Whatever happens (a compile error, Ctrl-C, SIGTERM), the temporary folder is removed.
    """
    root = path.parent
    try:
        root.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(OSError):
            root.chmod(root.stat().st_mode | 0o755)
        with _lock(root):
            if not force and damage(path) is None:
                return path
            _sweep(root)
            tmp = Path(tempfile.mkdtemp(prefix="build-", dir=root))
            try:
                built = produce(tmp)
                os.chmod(built, 0o755)
                record = {
                    **meta,
                    "size": built.stat().st_size,
                    "sha256": _sha256(built),
                    "built": time.strftime("%Y-%m-%dT%H:%M:%S"),
                }
                man_tmp = tmp / "manifest.json"
                man_tmp.write_text(json.dumps(record, indent=1))
                os.chmod(man_tmp, 0o644)
                with contextlib.suppress(FileNotFoundError):
                    _manifest(path).unlink()  # no reader may pair the new file with an old one
                os.replace(built, path)
                os.replace(man_tmp, _manifest(path))
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
    except _Terminated:
        os.kill(os.getpid(), signal.SIGTERM)  # the previous handler again: end as SIGTERM would
        raise BuildInterrupted("the build was stopped by SIGTERM") from None
    except OSError as exc:
        raise NativeBuildError(
            f"cannot write the compiled file {path} ({exc.strerror or exc}); set "
            "PUMA_FUZZY_CACHE_DIR to a writable folder"
        ) from exc
    return path


class _Terminated(BaseException):
    """SIGTERM arrived while a tool ran (re-delivered once the tool is killed)."""


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """In the main thread, turn SIGTERM into :class:`_Terminated` for the duration."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise _Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_tool(
    cmd: Sequence[str], *, what: str, env: dict[str, str] | None = None, timeout: float = 900
) -> str:
    """Run a compiler (or the generator) in its own process group; return its stderr.

    Ctrl-C, SIGTERM or a timeout kill the whole group (no orphaned ``cc1plus``).

    Raises:
        NativeBuildError: the tool failed (the tail of its messages), could not start, or ran
            out of time.
        BuildInterrupted: Ctrl-C or SIGTERM (for Ctrl-C, after the tool is killed).

    """
    try:
        proc = subprocess.Popen(
            list(cmd),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            start_new_session=True,
        )
    except OSError as exc:
        raise NativeBuildError(f"{what}: cannot run {cmd[0]!r} ({exc})") from exc
    try:
        with _sigterm_raises():
            out, err = proc.communicate(timeout=timeout)
    except BaseException as exc:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        if isinstance(exc, subprocess.TimeoutExpired):
            raise NativeBuildError(f"{what}: {cmd[0]} ran for more than {timeout:.0f} s") from None
        raise  # Ctrl-C, or SIGTERM (re-sent by publish once its temporary folder is gone)
    if proc.returncode != 0:
        tail = "\n".join((err or out).strip().splitlines()[-15:])
        raise NativeBuildError(f"{what} failed (exit {proc.returncode}):\n{tail}")
    return err


def say(message: str) -> None:
    """One progress line on stderr (builds are rare and slow enough to be announced)."""
    print(f"puma_fuzzy: {message}", file=sys.stderr, flush=True)
