r"""Generated dynamics: Pinocchio's RNEA and ABA as straight-line C, for the compiled step.

Pinocchio's recursive algorithms, compiled as templates, cost about 1.5 us per RNEA + ABA of
a 3-joint arm here. Run once on ``casadi::SX`` symbols, the same algorithms leave the
sequence of floating-point operations they perform, which casadi writes out as plain C:
about 0.25 us for both. No dynamics are written by hand:

1. **the generator** (``native/generator.cpp``, built once per machine and pin/casadi
   version, about 40 s with g++) builds a Pinocchio model of a robot *structure* (joint types,
   axes, parents, placements) on ``casadi::SX``, with the inertial parameters as symbols, and
   runs ``pinocchio::rnea`` and ``pinocchio::aba`` on it;
2. **one library per structure** (about 0.5-1.5 s with cc): its C code, compiled;
   every plant of the structure (a batch of perturbed arms) shares it, with its own
   parameter row :func:`parameters`:
   ``p = [m, c, I_c (xx xy yy xz yz zz)] per joint, armature (nv), gravity (3)``.

Both are built at first use (a progress line says so) into ``$PUMA_FUZZY_CACHE_DIR``
(default ``~/.cache/puma_fuzzy``), checked before they are used
(:mod:`~puma_fuzzy.model.native_cache`), and agree with ``pin.rnea`` / ``pin.aba`` to about
1e-14 relative (tested to 1e-12). Without a compiler, or when a build fails, the simulation
kernel reaches the robot through Pinocchio's Python bindings (the same numbers to rounding,
about 10x slower for one plant, 4x for a batch) and one warning names the slowdown and the
fix. ``PUMA_FUZZY_NATIVE=0`` turns it off.

Structures: joints with one degree of freedom (revolute or prismatic, about a frame axis or
any axis), nq = nv, gravity without an angular part; :func:`unsupported_reason` names
anything else (which runs in the Python loop).
"""

from __future__ import annotations

import ctypes
import os
import platform
import shutil
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from ..errors import ConfigurationError
from . import native_cache as cache
from .native_cache import NativeBuildError

__all__ = [
    "GeneratedDynamics",
    "NativeBuildError",
    "NativeFallbackWarning",
    "NativeRows",
    "available",
    "build",
    "disabled",
    "dynamics_for",
    "generator_path",
    "library_path",
    "parameters",
    "status",
    "structure_text",
    "unsupported_reason",
]

SOURCE = Path(__file__).with_name("native") / "generator.cpp"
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
GENERATOR_FLAGS = ("-O0", "-std=c++17")  # it runs once per structure (0.1 s): compile it fast
LIBRARY_FLAGS = ("-O3", "-shared", "-fPIC")  # no -ffast-math: the operations stay Pinocchio's
GENERATOR_SECONDS = 40  # announced build time on 2 idle cores (measured 33 s; 70 s under load)


class NativeFallbackWarning(RuntimeWarning):
    """The generated dynamics are unavailable: runs go on in the slower Python loop."""


def disabled() -> bool:
    """Tell whether ``PUMA_FUZZY_NATIVE=0`` turns the compiled step off."""
    return os.environ.get("PUMA_FUZZY_NATIVE", "1") == "0"


# ---- toolchain ---------------------------------------------------------------------------
def _pin_prefix() -> Path:
    """Return the cmeel prefix of the installed pin wheel (headers under include/)."""
    for parent in Path(pin.__file__).resolve().parents:
        if (parent / "include" / "pinocchio").is_dir():
            return parent
    raise NativeBuildError(
        f"no Pinocchio headers next to {pin.__file__}; the generated dynamics need the pin "
        "wheel from PyPI (it ships include/pinocchio)"
    )


def _eigen_dir(prefix: Path) -> Path:
    for d in (prefix / "include" / "eigen3", Path("/usr/include/eigen3")):
        if (d / "Eigen" / "Core").is_file():
            return d
    raise NativeBuildError(
        "no Eigen headers; pip install cmeel-eigen (a dependency of puma_fuzzy) or apt-get "
        "install libeigen3-dev"
    )


def _casadi() -> tuple[str, Path]:
    """Return casadi's version and the folder with its headers and libcasadi."""
    try:
        import casadi
    except ImportError as exc:
        raise NativeBuildError(
            f"casadi does not import ({exc}); pip install casadi (a dependency of puma_fuzzy)"
        ) from exc
    root = Path(casadi.__file__).resolve().parent
    if not (root / "include" / "casadi" / "casadi.hpp").is_file():
        raise NativeBuildError(
            f"the casadi package at {root} has no C++ headers; install the casadi wheel from "
            "PyPI (pip install --force-reinstall casadi)"
        )
    return str(getattr(casadi, "__version__", "unknown")), root


_TOOLS: dict[str, tuple[str, str] | None] = {}


def _tool(kind: str) -> tuple[str, str] | None:
    """(path, ``--version`` line) of the C++ (kind "c++") or C ("cc") compiler, or None."""
    if kind not in _TOOLS:
        env = "CXX" if kind == "c++" else "CC"
        names = ("c++", "g++", "clang++") if kind == "c++" else ("cc", "gcc", "clang")
        found = os.environ.get(env) or next(filter(None, map(shutil.which, names)), None)
        ident = None
        if found:
            try:
                out = subprocess.run([found, "--version"], capture_output=True, text=True,
                                     timeout=60)  # fmt: skip
                ident = (out.stdout.splitlines() or [""])[0] if out.returncode == 0 else None
            except (OSError, subprocess.TimeoutExpired):
                ident = None
        _TOOLS[kind] = (found, ident) if found and ident else None
    return _TOOLS[kind]


def _need(kind: str) -> tuple[str, str]:
    tool = _tool(kind)
    if tool is None:
        name = "C++" if kind == "c++" else "C"
        raise NativeBuildError(
            f"no {name} compiler found (tried ${'CXX' if kind == 'c++' else 'CC'} and the usual "
            "names on PATH); install one, e.g. apt-get install g++"
        )
    return tool


def _platform_fields() -> list[str]:
    return [
        platform.system(),
        platform.machine(),
        f"python {sys.version_info[0]}.{sys.version_info[1]}",
        f"pin {pin.__version__}",
    ]


def _generator_base() -> str:
    version, _ = _casadi()
    return cache.key(SOURCE.read_text(), *_platform_fields(), f"casadi {version}",
                     *DEFINES, *GENERATOR_FLAGS)  # fmt: skip


def generator_path() -> Path:
    """Return the generator executable for this machine (built or not)."""
    tool = _tool("c++")
    return cache.find("pf_codegen", _generator_base(), None if tool is None else cache.key(tool[1]))


def build_generator(*, force: bool = False) -> Path:
    """Compile the generator (about 40 s with g++) unless a whole one is cached; return it."""
    cxx, ident = _need("c++")
    prefix = _pin_prefix()
    eigen = _eigen_dir(prefix)
    version, cas = _casadi()
    path = cache.find("pf_codegen", _generator_base(), cache.key(ident))
    if not force and cache.damage(path) is None:
        return path

    def produce(tmp: Path) -> Path:
        out = tmp / "pf_codegen"
        cache.say(
            f"building the dynamics generator from Pinocchio's templates (once per machine, "
            f"about {GENERATOR_SECONDS} s on 2 cores) -> {path}"
        )
        t0 = time.perf_counter()
        cache.run_tool(
            [cxx, *GENERATOR_FLAGS, *(f"-D{d}" for d in DEFINES), f"-I{prefix / 'include'}",
             f"-I{eigen}", f"-I{cas / 'include'}", str(SOURCE), "-o", str(out), f"-L{cas}",
             "-lcasadi", f"-Wl,-rpath,{cas}"],
            what=f"compiling {SOURCE.name}",
        )  # fmt: skip
        cache.say(f"built the dynamics generator in {time.perf_counter() - t0:.0f} s")
        return out

    meta = {"what": "generator", "compiler": ident, "casadi": version, "pin": pin.__version__}
    return cache.publish(path, produce, meta, force=force)


# ---- structures and parameters -------------------------------------------------------------
def unsupported_reason(model: pin.Model) -> str | None:
    """Why no dynamics can be generated for ``model`` (None when they can); names the joint."""
    for j in range(1, model.njoints):
        kind = model.joints[j].shortname()
        if kind not in JOINT_CODES:
            return (
                f"joint {model.names[j]!r} is a {kind} (generated dynamics: revolute or "
                "prismatic joints only)"
            )
    if model.nq != model.nv:  # pragma: no cover - every joint held has nq = nv = 1
        return f"nq = {model.nq} != nv = {model.nv} (a joint with a non-Euclidean configuration)"
    g = model.gravity.angular
    if g[0] != 0.0 or g[1] != 0.0 or g[2] != 0.0:
        return "gravity has an angular part (generated dynamics: linear gravity only)"
    return None


def _structure(model: pin.Model) -> tuple[list[int], list[int], np.ndarray]:
    """Joint codes, parents and the (n_joints, 15) axes and placements of a supported model."""
    nj = model.njoints - 1
    codes = [JOINT_CODES[model.joints[j].shortname()] for j in range(1, nj + 1)]
    numbers = np.zeros((nj, 15))
    for k, M in enumerate(list(model.jointPlacements)[1:]):
        H = M.homogeneous
        numbers[k, 3:12] = H[:3, :3].ravel()
        numbers[k, 12:] = H[:3, 3]
        if codes[k] in (3, 7):
            numbers[k, :3] = model.joints[k + 1].extract().axis
    return codes, list(model.parents)[1:], numbers


def structure_text(model: pin.Model) -> str:
    """Return the generator's input: joint count, then type, parent, axis, placement per joint.

    Floats are written with ``repr`` (exact round trip), so equal structures give equal text.
    """
    reason = unsupported_reason(model)
    if reason is not None:
        raise ConfigurationError(f"no generated dynamics for this model: {reason}")
    codes, parents, numbers = _structure(model)
    lines = [str(len(codes))]
    for code, parent, row in zip(codes, parents, numbers, strict=True):
        lines.append(" ".join([str(code), str(parent), *(repr(float(x)) for x in row)]))
    return "\n".join(lines) + "\n"


def _key(
    model: pin.Model, structure: tuple[list[int], list[int], np.ndarray] | None = None
) -> tuple[Any, ...]:
    """Return a cheap in-process key of the structure (what :func:`structure_text` writes).

    ``structure``: the model's :func:`_structure` when the caller has it already.
    """
    codes, parents, numbers = _structure(model) if structure is None else structure
    return tuple(codes), tuple(parents), numbers.tobytes()


def _same_structure(ref: tuple[list[int], list[int], np.ndarray], model: pin.Model) -> bool:
    codes, parents, numbers = _structure(model)
    return codes == ref[0] and parents == ref[1] and np.array_equal(numbers, ref[2])


_SYM = np.array([0, 1, 4, 2, 5, 8])  # xx, xy, yy, xz, yz, zz of a row-major 3x3


def parameters(model: pin.Model) -> np.ndarray:
    """Return the parameter row of ``model`` for its structure, shape (11 n_joints + 3,).

    Per joint: mass (kg), centre of mass (m), rotational inertia about it (kg m^2: xx, xy, yy,
    xz, yz, zz), in the joint frame; then the armature (kg m^2 or kg) and gravity (m/s^2).
    """
    nj = model.njoints - 1
    out = np.empty(11 * nj + 3)
    rows = out[: 10 * nj].reshape(nj, 10)
    for k, Y in enumerate(list(model.inertias)[1:]):
        rows[k, 0] = Y.mass
        rows[k, 1:4] = Y.lever
        rows[k, 4:] = Y.inertia.ravel()[_SYM]
    out[10 * nj : 11 * nj] = model.armature
    out[11 * nj :] = model.gravity.linear
    return out


# ---- one structure's library ---------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class GeneratedDynamics:
    """The generated RNEA and ABA of one structure, loaded (one per structure and process).

    Attributes:
        path: the library file.
        nv, n_params: joint count and the length of a parameter row.
        rnea_fn, aba_fn: addresses of ``pfg_rnea(p, q, v, a, tau)`` and
            ``pfg_aba(p, q, v, tau, ddq, world)``, for the compiled kernels.

    """

    path: Path
    lib: ctypes.CDLL
    nv: int
    n_params: int
    rnea_fn: int
    aba_fn: int

    def _call(self, fn: Any, p: np.ndarray, q: Any, v: Any, x: Any, *extra: int) -> np.ndarray:
        args = [np.ascontiguousarray(y, dtype=np.float64) for y in (p, q, v, x)]
        if args[0].shape != (self.n_params,) or any(a.shape != (self.nv,) for a in args[1:]):
            raise ConfigurationError(
                f"expected p of shape ({self.n_params},) and q, v, x of shape ({self.nv},); "
                f"got {[a.shape for a in args]}"
            )
        out = np.empty(self.nv)
        fn(*(ctypes.c_void_p(a.ctypes.data) for a in args), ctypes.c_void_p(out.ctypes.data),
           *extra)  # fmt: skip
        return out

    def rnea(self, p: np.ndarray, q: Any, v: Any, a: Any) -> np.ndarray:
        """M(q) a + C(q, v) v + G(q), N m, for parameters p and one state (n,)."""
        return self._call(self.lib.pfg_rnea, p, q, v, a)

    def aba(self, p: np.ndarray, q: Any, v: Any, tau: Any) -> np.ndarray:
        """M(q)^-1 (tau - C(q, v) v - G(q)), rad/s^2, for parameters p and one state (n,)."""
        return self._call(self.lib.pfg_aba, p, q, v, tau, 0)

    def __reduce__(self) -> Any:
        raise TypeError("GeneratedDynamics is a process-local library; pickle the pin.Model")


_LOADED: dict[tuple[Any, ...], GeneratedDynamics] = {}  # per structure (:func:`_key`)
_FAILED: dict[tuple[Any, ...], str] = {}  # per structure: why it could not be had (no retry)
_WARNED: list[str] = []


def _library_keys(text: str) -> tuple[str, str | None]:
    tool = _tool("cc")
    return cache.key(text, _generator_base(), *LIBRARY_FLAGS), (
        None if tool is None else cache.key(tool[1])
    )


def library_path(model: pin.Model) -> Path:
    """Return the cache file of the generated dynamics of ``model``'s structure (built or not)."""
    base, cc = _library_keys(structure_text(model))
    return cache.find("dyn", base, cc, ".so")


def _load(path: Path, model: pin.Model) -> GeneratedDynamics:
    """Load a whole library file and check it against Pinocchio at one state."""
    reason = cache.damage(path)
    if reason is not None:
        raise NativeBuildError(reason)
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        raise NativeBuildError(f"{path} is not a generated dynamics library ({exc})") from exc
    try:
        dyn = _checked(lib, path, model)
    except NativeBuildError:
        _unload(lib)  # else dlopen would hand back this library for the rebuilt file
        raise
    return dyn


def _unload(lib: ctypes.CDLL) -> None:
    import _ctypes

    _ctypes.dlclose(lib._handle)  # type: ignore[attr-defined]


def _checked(lib: ctypes.CDLL, path: Path, model: pin.Model) -> GeneratedDynamics:
    """Return the library's functions once its sizes and one RNEA match Pinocchio."""
    try:
        nv, n_params = int(lib.pfg_nv()), int(lib.pfg_n_params())
        rnea_fn = ctypes.cast(lib.pfg_rnea, ctypes.c_void_p).value
        aba_fn = ctypes.cast(lib.pfg_aba, ctypes.c_void_p).value
    except AttributeError as exc:
        raise NativeBuildError(f"{path} is not a generated dynamics library ({exc})") from exc
    p = parameters(model)
    if nv != model.nv or n_params != p.size or not rnea_fn or not aba_fn:
        raise NativeBuildError(f"{path} is for another structure (nv {nv}, {n_params} parameters)")
    lib.pfg_rnea.restype = None
    lib.pfg_aba.restype = None
    dyn = GeneratedDynamics(path, lib, nv, n_params, int(rnea_fn), int(aba_fn))
    q = np.linspace(-0.7, 0.9, nv)
    v = np.linspace(0.5, -0.3, nv)
    a = np.linspace(1.0, 2.0, nv)
    expected = pin.rnea(model, model.createData(), q, v, a)
    got = dyn.rnea(p, q, v, a)
    if not np.allclose(got, expected, rtol=1e-9, atol=1e-9 * (1 + np.abs(expected).max())):
        raise NativeBuildError(f"{path} does not reproduce pin.rnea (a foreign or stale file)")
    return dyn


def _build_library(path: Path, text: str, name: str, force: bool) -> Path:
    cc, ident = _need("cc")
    generator = build_generator()
    _, cas = _casadi()

    def produce(tmp: Path) -> Path:
        (tmp / "structure.txt").write_text(text)
        t0 = time.perf_counter()
        env = {**os.environ, "LD_LIBRARY_PATH": os.pathsep.join(
            filter(None, [str(cas), os.environ.get("LD_LIBRARY_PATH")]))}  # fmt: skip
        cache.run_tool([str(generator), str(tmp / "structure.txt"), str(tmp / "dyn.c")],
                       what="generating the dynamics", env=env)  # fmt: skip
        out = tmp / "dyn.so"
        cache.run_tool([cc, *LIBRARY_FLAGS, str(tmp / "dyn.c"), "-o", str(out), "-lm"],
                       what="compiling the generated dynamics")  # fmt: skip
        cache.say(f"generated the dynamics of {name} in {time.perf_counter() - t0:.1f} s -> {path}")
        return out

    meta = {"what": "dynamics", "structure": text, "compiler": ident}
    return cache.publish(path, produce, meta, force=force)


def dynamics_for(
    model: pin.Model,
    *,
    name: str = "robot",
    build: bool = True,
    structure: tuple[list[int], list[int], np.ndarray] | None = None,
) -> GeneratedDynamics:
    """Return the generated dynamics of ``model``'s structure, loaded (built first when needed).

    A damaged cached file is rebuilt (with a compiler) or refused. ``structure``: the model's
    :func:`_structure`, when the caller has computed it.

    Raises:
        ConfigurationError: the structure is not supported (:func:`unsupported_reason`).
        NativeBuildError: no compiler, or the build failed; the message says what to do.

    """
    reason = unsupported_reason(model)
    if reason is not None:
        raise ConfigurationError(f"no generated dynamics for this model: {reason}")
    key = _key(model, structure)
    if key in _LOADED:
        return _LOADED[key]
    if key in _FAILED:
        raise NativeBuildError(_FAILED[key])
    text = structure_text(model)
    try:
        base, cc = _library_keys(text)
        path = cache.find("dyn", base, cc, ".so")
        reason = cache.damage(path)
        if reason is not None:
            if not build:
                raise NativeBuildError(f"no usable generated dynamics: {reason}")
            if path.exists():
                if cc is None:
                    raise NativeBuildError(
                        f"the cached dynamics are damaged ({reason}) and no C compiler is on "
                        "PATH to rebuild them"
                    )
                cache.say(f"the cached dynamics are damaged ({reason}); rebuilding")
            path = _build_library(path, text, name, force=path.exists())
        try:
            dyn = _load(path, model)
        except NativeBuildError as exc:
            if not build or cc is None:
                raise
            cache.say(f"the cached dynamics are unusable ({exc}); rebuilding")
            dyn = _load(_build_library(path, text, name, force=True), model)
    except cache.BuildInterrupted:
        raise
    except NativeBuildError as exc:
        _FAILED[key] = str(exc)
        raise
    _LOADED[key] = dyn
    return dyn


def fallback(reason: str) -> str:
    """Warn once per process that runs use Pinocchio's bindings, and why; return the reason."""
    if not _WARNED:
        _WARNED.append(reason)
        warnings.warn(
            "puma_fuzzy: the generated dynamics are unavailable, so simulations reach the robot "
            "through Pinocchio's Python bindings (the same numbers, about 10x slower for one "
            f"plant, 4x for a batch): {reason}. Fix: install a C/C++ compiler "
            "(apt-get install g++), then run `puma-fuzzy build-native`.",
            NativeFallbackWarning,
            stacklevel=3,
        )
    return reason


def _reset() -> None:
    """Forget what this process loaded, built or warned (for tests that change the setup)."""
    _LOADED.clear()
    _FAILED.clear()
    _WARNED.clear()
    _TOOLS.clear()


def available() -> bool:
    """Tell whether the generated dynamics can be used (built, or buildable on this machine)."""
    if disabled():
        return False
    try:
        _casadi()
        if cache.damage(generator_path()) is None:
            return True
        _need("c++")
        _need("cc")
    except NativeBuildError:
        return False
    return True


def status() -> str:
    """One line that tells the truth: built (and whole), damaged, buildable, or why not."""
    if disabled():
        return "native step off (PUMA_FUZZY_NATIVE=0)"
    try:
        _casadi()
        path = generator_path()
    except NativeBuildError as exc:
        return f"generated dynamics unavailable: {exc}"
    reason = cache.damage(path)
    if reason is None:
        n = len([p for p in cache.cache_dir().glob("dyn-*.so") if cache.damage(p) is None])
        return f"generated dynamics ready: generator {path}; {n} structure(s) built"
    if path.exists():
        return f"generated dynamics damaged: {reason}; run `puma-fuzzy build-native --force`"
    if _tool("c++") is None or _tool("cc") is None:
        return (
            "generated dynamics unavailable: no C/C++ compiler on PATH and nothing built; "
            "install g++, then run `puma-fuzzy build-native`"
        )
    return (
        "generated dynamics not built yet (built at first use, or `puma-fuzzy build-native`; "
        f"writes {path})"
    )


def build(*, force: bool = False, quiet: bool = True) -> Path:
    """Build the generator and the Puma 600's dynamics (what the paper's experiment uses).

    ``force`` rebuilds both. Returns the generator's path.

    Raises:
        NativeBuildError: no compiler, no headers, or a build failed (its message tail).

    """
    path = build_generator(force=force)
    from .puma import load_puma

    robot = load_puma()
    key = _key(robot.model)
    _LOADED.pop(key, None)
    _FAILED.pop(key, None)
    if force:  # else dynamics_for builds it when it is missing or damaged
        _build_library(library_path(robot.model), structure_text(robot.model), "the Puma 600", True)
    dynamics_for(robot.model, name="the Puma 600")
    if not quiet:
        cache.say(status())
    return path


@dataclass(frozen=True, eq=False)
class NativeRows:
    """The generated dynamics of the rows of a batch (one structure), with friction.

    Attributes:
        params: (R, n_params) parameter rows (one per distinct model).
        handles: (R,) int64 addresses of the rows' parameter rows (R = 1: one for every row).
        Fv, Fc: (R, n) viscous (N m s/rad) and dry (N m) friction coefficients.
        world: kept for the kernels' call signature (the generated ABA has one convention).
        rnea_fn, aba_fn: the structure's function addresses.
        dynamics: the loaded library (kept alive with the addresses).

    """

    params: np.ndarray
    handles: np.ndarray
    Fv: np.ndarray
    Fc: np.ndarray
    world: int
    rnea_fn: int
    aba_fn: int
    dynamics: GeneratedDynamics

    @classmethod
    def of(
        cls, models: list[pin.Model], Fv: np.ndarray, Fc: np.ndarray, world: bool, name: str = ""
    ) -> NativeRows:
        """One parameter row per distinct pin.Model (repeated models share one).

        Raises:
            ConfigurationError: the models are not of one structure, or not supported.
            NativeBuildError: the generated dynamics could not be had.

        """
        first = _structure(models[0])
        dyn = dynamics_for(models[0], name=name or "this robot", structure=first)
        distinct = {id(m): m for m in models[1:] if m is not models[0]}
        if not all(_same_structure(first, m) for m in distinct.values()):
            raise ConfigurationError(
                "the rows' models differ in structure (joints, axes or placements); the "
                "generated dynamics serve one structure"
            )
        index: dict[int, int] = {}
        rows: list[np.ndarray] = []
        for m in models:
            if id(m) not in index:
                index[id(m)] = len(rows)
                rows.append(parameters(m))
        params = np.ascontiguousarray(np.stack(rows))
        stride = params.shape[1] * params.itemsize
        handles = np.array(
            [params.ctypes.data + index[id(m)] * stride for m in models], dtype=np.int64
        )
        if len(index) == 1:
            handles = handles[:1]
        n = dyn.nv
        return cls(
            params,
            handles,
            np.ascontiguousarray(np.asarray(Fv, dtype=np.float64).reshape(-1, n)),
            np.ascontiguousarray(np.asarray(Fc, dtype=np.float64).reshape(-1, n)),
            int(world),
            dyn.rnea_fn,
            dyn.aba_fn,
            dyn,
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
