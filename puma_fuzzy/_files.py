"""Atomic file output and output-path checks shared by the whole package (internal).

Every file the toolkit writes goes through :func:`atomic_write`: the data goes to a
temporary file in the target's directory, is flushed and fsynced, then replaces the
target with :func:`os.replace` (atomic on POSIX and Windows). A failed write (full disk,
file-size limit, Ctrl-C) leaves the earlier file byte for byte as it was, and removes
the temporary file.

Path problems a user can cause (the target is a directory, lies under a regular file,
or its directory is not writable) raise :class:`~puma_fuzzy.errors.InputError` naming
the path; an I/O failure while writing (e.g. ``ENOSPC``) re-raises the ``OSError``.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from .errors import InputError

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_text", "check_output_path"]


def _nearest_existing(p: Path) -> Path:
    """Return ``p`` or its nearest ancestor that exists."""
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _path_error(p: Path, what: str) -> InputError | None:
    """Describe why ``p`` cannot be written as a file, or return None if it looks writable."""
    if p.is_dir():
        return InputError(
            f"{what} {str(p)!r} is a directory; give the path of a file (inside it, or elsewhere)"
        )
    base = _nearest_existing(p.parent)
    if not base.is_dir():
        return InputError(
            f"{what} {str(p)!r} lies under {str(base)!r}, which is a regular file, not a "
            f"directory; choose a path in a directory"
        )
    return None


def check_output_path(path: str | os.PathLike[str], what: str = "output file") -> Path:
    """Check, before any work, that ``path`` can be written as a file; return it as a Path.

    The nearest existing directory is probed by creating and removing an empty file (this
    also catches read-only file systems and running as root, where ``os.access`` lies).
    Missing parent directories are not created here (:func:`atomic_write` does that).

    Raises:
        InputError: the path is a directory, lies under a regular file, or is not writable.

    """
    p = Path(path)
    err = _path_error(p, what)
    if err is not None:
        raise err
    base = _nearest_existing(p.parent)
    probe = base / f".{p.name}.{secrets.token_hex(4)}.probe"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise InputError(
            f"{what} {str(p)!r} cannot be written: directory {str(base)!r} is not writable "
            f"({exc.strerror}); choose another path or fix its permissions"
        ) from exc
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)
    return p


def _open_temp(p: Path, what: str) -> tuple[int, Path]:
    """Create the parent directories and an exclusive temporary file beside ``p``."""
    err = _path_error(p, what)
    if err is not None:
        raise err
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(
            f"cannot create directory {str(p.parent)!r} for {what} {str(p)!r}: "
            f"{exc.strerror}; choose another path or fix its permissions"
        ) from exc
    for _ in range(100):
        tmp = p.with_name(f".{p.name}.{secrets.token_hex(6)}.tmp")
        try:
            # 0o666 & ~umask, the mode a plain open() would give the target
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:
            continue
        except OSError as exc:
            raise InputError(
                f"{what} {str(p)!r} cannot be written: directory {str(p.parent)!r} is not "
                f"writable ({exc.strerror}); choose another path or fix its permissions"
            ) from exc
    raise InputError(f"cannot create a temporary file beside {str(p)!r}")  # pragma: no cover


def atomic_write(
    path: str | os.PathLike[str],
    writer: Callable[[IO[Any]], Any],
    *,
    text: bool = False,
    encoding: str = "utf-8",
    newline: str | None = None,
    what: str = "output file",
) -> Path:
    """Call ``writer(fh)`` on a temporary file beside ``path``, then move it onto ``path``.

    Args:
        path: target file; missing parent directories are created.
        writer: writes the whole content to the open file ``fh`` (binary unless ``text``).
        text: open in text mode (else binary).
        encoding: text encoding (text mode only).
        newline: as for :func:`open` (text mode only; ``""`` for the csv module).
        what: how messages name the file ("result file", "HTML file", ...).

    Returns:
        ``path`` as a Path.

    Raises:
        InputError: the path is a directory, lies under a regular file, is not writable.
        OSError: writing failed (e.g. disk full); the earlier file is unchanged.

    """
    p = Path(path)
    fd, tmp = _open_temp(p, what)
    try:
        mode = "w" if text else "wb"
        kwargs: dict[str, Any] = {"encoding": encoding, "newline": newline} if text else {}
        with os.fdopen(fd, mode, **kwargs) as fh:
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())
        with contextlib.suppress(FileNotFoundError):
            os.chmod(tmp, stat.S_IMODE(os.stat(p).st_mode))  # keep the old file's mode
        try:
            os.replace(tmp, p)
        except IsADirectoryError as exc:  # the target became a directory meanwhile
            raise InputError(f"{what} {str(p)!r} is a directory; give a file path") from exc
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, InputError) and not exc.filename:
            exc.filename = str(p)  # "[Errno 28] No space left on device: 'path'"
        raise
    _fsync_dir(p.parent)
    return p


def _fsync_dir(directory: Path) -> None:
    """Make the rename durable (POSIX); a no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, **kwargs: Any) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda fh: fh.write(data), **kwargs)


def atomic_write_text(
    path: str | os.PathLike[str], data: str, *, encoding: str = "utf-8", **kwargs: Any
) -> Path:
    """Write the string ``data`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda fh: fh.write(data), text=True, encoding=encoding, **kwargs)
