r"""Pinocchio's RNEA and ABA called from compiled code: the library behind the compiled step.

Python reaches Pinocchio through its bindings, about 1 us of call overhead per call. The
compiled step (:mod:`~puma_fuzzy.sim.compiled_step`) calls Pinocchio's C++ API instead,
through a small library built from ``native/pinocchio_step.cpp`` against the installed
``pin`` wheel's headers (and Eigen's, from ``cmeel-eigen``). The library holds no dynamics of
its own: it rebuilds a ``pin.Model`` from its numbers (joint types, axes, parents, placements,
inertias, armature, gravity) and runs ``pinocchio::rnea`` and ``pinocchio::aba`` on it, bitwise
equal to ``pin.rnea`` and ``pin.aba`` (tested).

The library is built once, on request (:func:`build`, ``puma-fuzzy build-native``; about a
minute with g++), into ``$PUMA_FUZZY_CACHE_DIR`` (default ``~/.cache/puma_fuzzy``), keyed by
the source, the pin version and the compiler. Without it every simulation runs the Python
loop (the same numbers, slower). ``PUMA_FUZZY_NATIVE=0`` ignores a built library.

Models: joints with one degree of freedom (revolute or prismatic, about a frame axis or any
axis) and nq = nv; anything else is reported by :func:`unsupported_reason` and runs in Python.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from ..errors import ConfigurationError

__all__ = [
    "NativeBuildError",
    "NativeModel",
    "NativeRows",
    "available",
    "build",
    "library",
    "library_path",
    "status",
    "unsupported_reason",
]

SOURCE = Path(__file__).with_name("native") / "pinocchio_step.cpp"
JOINT_CODES = {
    "JointModelRX": 0,
    "JointModelRY": 1,
    "JointModelRZ": 2,
    "JointModelRevoluteUnaligned": 3,
    "JointModelPX": 4,
    "JointModelPY": 5,
    "JointModelPZ": 6,
    "JointModelPrismaticUnaligned": 7,
}
# the compile definitions pin's CMake config asks of its users
DEFINES = (
    "BOOST_MPL_LIMIT_LIST_SIZE=30",
    "BOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "BOOST_FUSION_INVOKE_MAX_ARITY=12",
    "NDEBUG",
)
FLAGS = ("-O3", "-std=c++17", "-shared", "-fPIC")


class NativeBuildError(ConfigurationError):
    """The native library could not be built (no compiler, no headers, a compile error)."""


def cache_dir() -> Path:
    """Where built libraries live: ``$PUMA_FUZZY_CACHE_DIR`` or ``~/.cache/puma_fuzzy``."""
    env = os.environ.get("PUMA_FUZZY_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "puma_fuzzy"


def _prefix() -> Path:
    """Return the cmeel prefix of the installed pin wheel (headers under include/)."""
    for parent in Path(pin.__file__).resolve().parents:
        if (parent / "include" / "pinocchio").is_dir():
            return parent
    raise NativeBuildError(
        f"no Pinocchio headers next to {pin.__file__}; the native step needs the pin wheel "
        "from PyPI (it ships include/pinocchio)"
    )


def _eigen_dir(prefix: Path) -> Path:
    for d in (prefix / "include" / "eigen3", Path("/usr/include/eigen3")):
        if (d / "Eigen" / "Core").is_file():
            return d
    raise NativeBuildError(
        "no Eigen headers; pip install cmeel-eigen (a dependency of puma_fuzzy) or apt-get "
        "install libeigen3-dev"
    )


def _compiler() -> str:
    cxx = os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++")
    if not cxx:
        raise NativeBuildError(
            "no C++ compiler found (tried $CXX, c++, g++); install one, e.g. apt-get install g++"
        )
    return cxx


def _compiler_id(cxx: str) -> str:
    try:
        out = subprocess.run([cxx, "--version"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise NativeBuildError(f"the C++ compiler {cxx!r} does not run: {exc}") from exc
    return out.stdout.splitlines()[0] if out.stdout else cxx


def library_path(cxx: str | None = None) -> Path:
    """Return the library file for this source, pin version and compiler (built or not).

    Worked out once per process and compiler (it runs ``c++ --version``).
    """
    cxx = cxx or _compiler()
    known = _PATHS.get((cxx, str(cache_dir())))
    if known is not None:
        return known
    key = hashlib.sha256(
        "\n".join(
            [SOURCE.read_text(), pin.__version__, _compiler_id(cxx), *DEFINES, *FLAGS]
        ).encode()
    ).hexdigest()[:16]
    path = cache_dir() / f"pinocchio_step-{pin.__version__}-{key}.so"
    _PATHS[(cxx, str(cache_dir()))] = path
    return path


_PATHS: dict[tuple[str, str], Path] = {}


def build(*, force: bool = False, quiet: bool = True) -> Path:
    """Compile the native library (about a minute with g++) unless it is built; return its path.

    Safe to call from several processes at once: one compiles, the others wait for it.

    Raises:
        NativeBuildError: no compiler, no headers, or the compile failed (its message tail).

    """
    cxx = _compiler()
    path = library_path(cxx)
    if path.exists() and not force:
        return path
    prefix = _prefix()
    eigen = _eigen_dir(prefix)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.parent / ".build.lock", "w") as lock:
        try:
            import fcntl

            fcntl.flock(lock, fcntl.LOCK_EX)
        except ImportError:  # pragma: no cover - not POSIX: no lock
            pass
        if path.exists() and not force:
            return path
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=path.parent)
        os.close(fd)
        cmd = [
            cxx,
            *FLAGS,
            *(f"-D{d}" for d in DEFINES),
            f"-I{prefix / 'include'}",
            f"-I{eigen}",
            str(SOURCE),
            "-o",
            tmp,
        ]
        if not quiet:
            print(f"building the native step (once, about a minute): {path}", file=sys.stderr)
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            os.unlink(tmp)
            tail = "\n".join(proc.stderr.strip().splitlines()[-15:])
            raise NativeBuildError(
                f"compiling {SOURCE.name} failed (exit {proc.returncode}):\n{tail}"
            )
        os.replace(tmp, path)
    _LOADED.clear()
    return path


_LOADED: dict[str, Any] = {}


def library() -> ctypes.CDLL | None:
    """Return the loaded library, or None when it is not built (or ``PUMA_FUZZY_NATIVE=0``)."""
    if os.environ.get("PUMA_FUZZY_NATIVE", "1") == "0":
        return None
    if "lib" in _LOADED:
        return _LOADED["lib"]
    lib = None
    try:
        path = library_path()
    except NativeBuildError:
        path = None
    if path is not None and path.exists():
        lib = ctypes.CDLL(str(path))
        vp = ctypes.c_void_p
        lib.pfs_new.restype = vp
        lib.pfs_new.argtypes = [ctypes.c_int] + [vp] * 7
        lib.pfs_free.argtypes = [vp]
        lib.pfs_nv.restype = ctypes.c_int
        lib.pfs_nv.argtypes = [vp]
        lib.pfs_share_data.restype = ctypes.c_int
        lib.pfs_share_data.argtypes = [vp, vp]
        lib.pfs_rnea.argtypes = [vp] * 5
        lib.pfs_aba.argtypes = [vp] * 5 + [ctypes.c_int]
        _LOADED["rnea"] = ctypes.cast(lib.pfs_rnea, vp).value
        _LOADED["aba"] = ctypes.cast(lib.pfs_aba, vp).value
    _LOADED["lib"] = lib
    return lib


def available() -> bool:
    """Tell whether the native library is built and loaded."""
    return library() is not None


def status() -> str:
    """One line: where the library is, or why it is not used and how to build it."""
    if os.environ.get("PUMA_FUZZY_NATIVE", "1") == "0":
        return "native step off (PUMA_FUZZY_NATIVE=0)"
    try:
        path = library_path()
    except NativeBuildError as exc:
        return f"native step unavailable: {exc}"
    if path.exists():
        return f"native step built: {path}"
    return f"native step not built; run `puma-fuzzy build-native` (writes {path})"


def function_addresses() -> tuple[int, int]:
    """Addresses of (rnea, aba) in the loaded library, for the compiled kernels."""
    if library() is None:
        raise ConfigurationError(status())
    return int(_LOADED["rnea"]), int(_LOADED["aba"])


def unsupported_reason(model: pin.Model) -> str | None:
    """Why the native library cannot hold ``model`` (None when it can); names the first joint."""
    for j in range(1, model.njoints):
        kind = model.joints[j].shortname()
        if kind not in JOINT_CODES:
            return f"joint {model.names[j]!r} is a {kind} (native step: revolute or prismatic only)"
    if model.nq != model.nv:  # pragma: no cover - every joint held has nq = nv = 1
        return f"nq = {model.nq} != nv = {model.nv} (a joint with a non-Euclidean configuration)"
    return None


class NativeModel:
    """A ``pin.Model`` rebuilt inside the native library (one model, its own data).

    Not picklable on purpose: a process rebuilds its own (the handle is an address).
    """

    def __init__(self, model: pin.Model):
        lib = library()
        if lib is None:
            raise ConfigurationError(status())
        reason = unsupported_reason(model)
        if reason is not None:
            raise ConfigurationError(f"the native step cannot hold this model: {reason}")
        nj = model.njoints - 1
        kinds = np.array([JOINT_CODES[model.joints[j].shortname()] for j in range(1, nj + 1)])
        axes = np.zeros((nj, 3))
        for j in range(1, nj + 1):
            if kinds[j - 1] in (3, 7):
                axes[j - 1] = np.asarray(model.joints[j].extract().axis, dtype=np.float64)
        place = np.array(
            [
                np.concatenate([M.rotation.ravel(), M.translation])
                for M in list(model.jointPlacements)[1:]
            ]
        ).reshape(nj, 12)
        inert = np.array(
            [
                np.concatenate([[Y.mass], Y.lever, Y.inertia.ravel()])
                for Y in list(model.inertias)[1:]
            ]
        ).reshape(nj, 13)
        arrays = [
            np.ascontiguousarray(kinds, dtype=np.int32),
            np.ascontiguousarray(list(model.parents)[1:], dtype=np.int32),
            np.ascontiguousarray(axes),
            np.ascontiguousarray(place),
            np.ascontiguousarray(inert),
            np.ascontiguousarray(model.armature, dtype=np.float64),
            np.ascontiguousarray(model.gravity.vector, dtype=np.float64),
        ]
        handle = lib.pfs_new(nj, *(a.ctypes.data for a in arrays))
        if not handle:
            raise ConfigurationError("the native library could not build this model")
        self._lib = lib
        self.handle = int(handle)
        self.nv = int(model.nv)

    def share_data(self, other: NativeModel) -> bool:
        """Use ``other``'s Pinocchio Data from now on (same joints); tell whether it could."""
        return bool(self._lib.pfs_share_data(self.handle, other.handle))

    def rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """M(q) a + C(q, v) v + G(q), N m, for one state (n,) (a check of the library)."""
        out = np.empty(self.nv)
        x = [np.ascontiguousarray(y, dtype=np.float64) for y in (q, v, a)]
        self._lib.pfs_rnea(self.handle, *(y.ctypes.data for y in x), out.ctypes.data)
        return out

    def aba(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, world: bool = True) -> np.ndarray:
        """M(q)^-1 (tau - C(q, v) v - G(q)), rad/s^2, for one state (n,)."""
        out = np.empty(self.nv)
        x = [np.ascontiguousarray(y, dtype=np.float64) for y in (q, v, tau)]
        self._lib.pfs_aba(self.handle, *(y.ctypes.data for y in x), out.ctypes.data, int(world))
        return out

    def __del__(self) -> None:
        lib = getattr(self, "_lib", None)
        if lib is not None and self.__dict__.get("handle"):
            lib.pfs_free(self.handle)
            self.handle = 0

    def __reduce__(self) -> Any:
        raise TypeError("a NativeModel is a process-local handle; pickle the pin.Model instead")


@dataclass(frozen=True, eq=False)
class NativeRows:
    """R native models for the rows of a batch (R = 1: one model for every row), with friction.

    Attributes:
        handles: (R,) int64 addresses of the models.
        Fv, Fc: (R, n) viscous (N m s/rad) and dry (N m) friction coefficients.
        world: 1 for ABA in the WORLD convention, 0 for LOCAL.
        models: the NativeModel objects (kept alive with the handles).

    """

    handles: np.ndarray
    Fv: np.ndarray
    Fc: np.ndarray
    world: int
    models: tuple[NativeModel, ...]

    @classmethod
    def of(cls, models: list[pin.Model], Fv: np.ndarray, Fc: np.ndarray, world: bool) -> NativeRows:
        """One native model per distinct pin.Model (repeated models share one).

        The models share one Pinocchio Data where their joints agree (a batch of one arm):
        the scratch of B rows stays in cache.
        """
        seen: dict[int, NativeModel] = {}
        built = []
        for m in models:
            if id(m) not in seen:
                seen[id(m)] = NativeModel(m)
            built.append(seen[id(m)])
        first = built[0]
        for b in seen.values():
            if b is not first:
                b.share_data(first)
        n = built[0].nv
        return cls(
            np.array([b.handle for b in built], dtype=np.int64),
            np.ascontiguousarray(np.asarray(Fv, dtype=np.float64).reshape(-1, n)),
            np.ascontiguousarray(np.asarray(Fc, dtype=np.float64).reshape(-1, n)),
            int(world),
            tuple(built),
        )


# ---- calls from numba kernels: the function address and the array pointers as integers ----
@intrinsic
def call_rnea(typingctx, fn, handle, q, v, a, out):  # type: ignore[no-untyped-def]
    """rnea(handle, q, v, a, out) through the function address fn (all int64)."""
    sig = types.void(fn, handle, q, v, a, out)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        ptr = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [ptr] * 5)
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(x, ptr) for x in args[1:]])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def call_aba(typingctx, fn, handle, q, v, tau, out, world):  # type: ignore[no-untyped-def]
    """aba(handle, q, v, tau, out, world) through the function address fn (all int64)."""
    sig = types.void(fn, handle, q, v, tau, out, world)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        ptr = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [ptr] * 5 + [i32])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        pointers = [builder.inttoptr(x, ptr) for x in args[1:6]]
        builder.call(f, [*pointers, builder.trunc(args[6], i32)])
        return context.get_dummy_value()

    return sig, codegen
