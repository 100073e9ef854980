r"""Plant uncertainty for Monte Carlo studies: frozen distributions and a seeded sampler.

A :class:`PlantUncertainty` states, for each argument of
:meth:`~puma_fuzzy.robot.Robot.perturbed`, a distribution (one for all bodies/joints or one
per body/joint). ``sample(n, seed)`` draws a :class:`ParameterTable`; ``plants(nominal,
table)`` turns it into Robots. Same seed, same table, bit for bit.

Support is checked before anything is drawn: a scale factor must stay > 0 (a Normal can go
negative: use :class:`TruncatedNormal`, :class:`LogNormal` or :class:`Uniform` with low > 0),
a payload mass >= 0 kg.

Distributions (all frozen dataclasses with ``support`` and ``sample(rng, size)``):

- :class:`Fixed` (value)
- :class:`Uniform` (low, high)
- :class:`Normal` (mean, std)
- :class:`TruncatedNormal` (mean, std, low, high), by rejection
- :class:`LogNormal` (median, sigma): exp(N(log median, sigma^2)), always > 0
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from ..errors import ConfigurationError

__all__ = [
    "Distribution",
    "Fixed",
    "LogNormal",
    "Normal",
    "ParameterTable",
    "PlantUncertainty",
    "TruncatedNormal",
    "Uniform",
]


def _finite(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{name} must be a number; got {value!r}") from exc
    if not math.isfinite(x):
        raise ConfigurationError(f"{name} must be finite; got {value!r}")
    return x


class Distribution:
    """Base of the frozen distributions: ``support`` (lo, hi) and ``sample(rng, size)``.

    ``open_low`` is True when the lower end of the support is never drawn (LogNormal's 0).
    """

    open_low = False

    @property
    def support(self) -> tuple[float, float]:  # pragma: no cover - abstract
        """(lowest, highest) value that can be drawn."""
        raise NotImplementedError

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:  # pragma: no cover
        """``size`` draws from ``rng``."""
        raise NotImplementedError


@dataclass(frozen=True)
class Fixed(Distribution):
    """Always ``value``."""

    value: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", _finite("Fixed value", self.value))

    @property
    def support(self) -> tuple[float, float]:
        """(lowest, highest) value that can be drawn."""
        return (self.value, self.value)

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """``size`` draws from ``rng``."""
        return np.full(size, self.value)


@dataclass(frozen=True)
class Uniform(Distribution):
    """Uniform on [low, high)."""

    low: float
    high: float

    def __post_init__(self) -> None:
        lo, hi = _finite("Uniform low", self.low), _finite("Uniform high", self.high)
        if not lo < hi:
            raise ConfigurationError(f"Uniform needs low < high; got low={lo!r}, high={hi!r}")
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    @property
    def support(self) -> tuple[float, float]:
        """(lowest, highest) value that can be drawn."""
        return (self.low, self.high)

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """``size`` draws from ``rng``."""
        return rng.uniform(self.low, self.high, size)


@dataclass(frozen=True)
class Normal(Distribution):
    """Gaussian N(mean, std^2); unbounded support (rejected for quantities that must be > 0)."""

    mean: float
    std: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "mean", _finite("Normal mean", self.mean))
        std = _finite("Normal std", self.std)
        if not std > 0:
            raise ConfigurationError(f"Normal std must be > 0; got {std!r} (use Fixed for 0)")
        object.__setattr__(self, "std", std)

    @property
    def support(self) -> tuple[float, float]:
        """(lowest, highest) value that can be drawn."""
        return (-math.inf, math.inf)

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """``size`` draws from ``rng``."""
        return rng.normal(self.mean, self.std, size)


@dataclass(frozen=True)
class TruncatedNormal(Distribution):
    """N(mean, std^2) conditioned on [low, high] (rejection sampling, seeded)."""

    mean: float
    std: float
    low: float
    high: float

    def __post_init__(self) -> None:
        for name in ("mean", "std", "low", "high"):
            object.__setattr__(self, name, _finite(f"TruncatedNormal {name}", getattr(self, name)))
        if not self.std > 0:
            raise ConfigurationError(f"TruncatedNormal std must be > 0; got {self.std!r}")
        if not self.low < self.high:
            raise ConfigurationError(
                f"TruncatedNormal needs low < high; got low={self.low!r}, high={self.high!r}"
            )
        # acceptance probability must not be tiny, or rejection would never end
        z = [(b - self.mean) / (self.std * math.sqrt(2.0)) for b in (self.low, self.high)]
        p = 0.5 * (math.erf(z[1]) - math.erf(z[0]))
        if p < 1e-3:
            raise ConfigurationError(
                f"TruncatedNormal keeps only {p:.2g} of its mass in [{self.low}, {self.high}]; "
                "move the mean inside the interval or widen it"
            )

    @property
    def support(self) -> tuple[float, float]:
        """(lowest, highest) value that can be drawn."""
        return (self.low, self.high)

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """``size`` draws from ``rng`` (rejection of draws outside [low, high])."""
        out = np.empty(size)
        filled = 0
        while filled < size:
            draw = rng.normal(self.mean, self.std, 2 * (size - filled) + 8)
            ok = draw[(draw >= self.low) & (draw <= self.high)][: size - filled]
            out[filled : filled + ok.size] = ok
            filled += ok.size
        return out


@dataclass(frozen=True)
class LogNormal(Distribution):
    """exp(N(log median, sigma^2)): positive, median ``median``."""

    open_low = True

    median: float
    sigma: float

    def __post_init__(self) -> None:
        med = _finite("LogNormal median", self.median)
        sig = _finite("LogNormal sigma", self.sigma)
        if not (med > 0 and sig > 0):
            raise ConfigurationError(
                f"LogNormal needs median > 0 and sigma > 0; got median={med!r}, sigma={sig!r}"
            )
        object.__setattr__(self, "median", med)
        object.__setattr__(self, "sigma", sig)

    @property
    def support(self) -> tuple[float, float]:
        """(lowest, highest) value that can be drawn."""
        return (0.0, math.inf)

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """``size`` draws from ``rng``."""
        return self.median * np.exp(rng.normal(0.0, self.sigma, size))


def _as_dists(name: str, value: Any) -> tuple[Distribution, ...]:
    if isinstance(value, Distribution):
        return (value,)
    if isinstance(value, (int, float)):
        return (Fixed(value),)
    if (
        isinstance(value, Sequence)
        and value
        and all(isinstance(d, (Distribution, int, float)) for d in value)
    ):
        return tuple(d if isinstance(d, Distribution) else Fixed(d) for d in value)
    raise ConfigurationError(
        f"{name} must be a distribution (Uniform, Normal, ...), a number, or one per "
        f"body/joint; got {value!r}"
    )


@dataclass(frozen=True)
class ParameterTable:
    """Sampled plant parameters, one row per plant (arguments of ``Robot.perturbed``).

    Attributes:
        mass_scale, inertia_scale: (B, nb) factors on each body's mass / rotational inertia.
        friction_scale: (B, n) factors on Fv and Fc.
        payload_mass: (B,) kg at the end-effector frame.
        seed: the seed that drew it.

    """

    mass_scale: np.ndarray
    inertia_scale: np.ndarray
    friction_scale: np.ndarray
    payload_mass: np.ndarray
    seed: int | None = None

    def __len__(self) -> int:
        return int(self.payload_mass.size)

    def row(self, i: int) -> dict[str, Any]:
        """Keyword arguments of ``Robot.perturbed`` for plant ``i``."""
        return {
            "mass_scale": self.mass_scale[i],
            "inertia_scale": self.inertia_scale[i],
            "friction_scale": self.friction_scale[i],
            "payload_mass": float(self.payload_mass[i]),
        }

    def as_dict(self) -> dict[str, np.ndarray]:
        """Columns by name."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "seed"}


@dataclass(frozen=True)
class PlantUncertainty:
    """Distributions of the arguments of :meth:`~puma_fuzzy.robot.Robot.perturbed`.

    Each field is a distribution (one draw per plant, applied to every body/joint), a
    sequence with one distribution per body (masses, inertias) or per joint (friction), or a
    number (fixed). ``inertia_scale=None`` reuses the mass draw (uniform density change).

    Raises:
        ConfigurationError: a distribution whose support allows a scale <= 0 (negative or
            zero masses, inertias, friction) or a negative payload.

    """

    mass_scale: Any = 1.0
    inertia_scale: Any = None
    friction_scale: Any = 1.0
    payload_mass: Any = 0.0
    _d: dict[str, tuple[Distribution, ...]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        d: dict[str, tuple[Distribution, ...]] = {}
        for name, positive in (
            ("mass_scale", True),
            ("inertia_scale", True),
            ("friction_scale", True),
            ("payload_mass", False),
        ):
            value = getattr(self, name)
            if value is None:
                continue
            dists = _as_dists(name, value)
            for k, dist in enumerate(dists):
                lo = dist.support[0]
                where = f"{name}[{k}]" if len(dists) > 1 else name
                if positive and not (lo > 0 or (lo == 0 and dist.open_low)):
                    what = "masses" if name == "mass_scale" else name.split("_")[0] + " values"
                    raise ConfigurationError(
                        f"{where} = {dist!r} can draw {lo} <= 0, i.e. zero or negative {what}; "
                        "use a distribution with positive support (Uniform with low > 0, "
                        "TruncatedNormal with low > 0, or LogNormal)"
                    )
                if not positive and lo < 0:
                    raise ConfigurationError(
                        f"{where} = {dist!r} can draw a negative payload mass ({lo} kg); use a "
                        "distribution with support >= 0 (Uniform(0, m), TruncatedNormal with "
                        "low >= 0, LogNormal)"
                    )
            if name == "payload_mass" and len(dists) != 1:
                raise ConfigurationError(
                    f"payload_mass takes one distribution (kg); got {len(dists)}"
                )
            d[name] = dists
        object.__setattr__(self, "_d", d)

    def sample(
        self, n_plants: int, seed: int | None, *, n_bodies: int, n_joints: int
    ) -> ParameterTable:
        """Draw ``n_plants`` parameter rows from ``numpy.random.default_rng(seed)``.

        Fields are drawn in a fixed order (mass, inertia, friction, payload; bodies/joints in
        order), so a seed always gives the same table.

        Raises:
            ConfigurationError: a per-body/joint sequence of the wrong length, or n_plants < 1.

        """
        if int(n_plants) < 1:
            raise ConfigurationError(f"n_plants must be >= 1; got {n_plants!r}")
        B = int(n_plants)
        rng = np.random.default_rng(seed)

        def draw(name: str, width: int) -> np.ndarray:
            dists = self._d[name]
            if len(dists) == 1:
                return np.repeat(dists[0].sample(rng, B)[:, None], width, axis=1)
            if len(dists) != width:
                raise ConfigurationError(
                    f"{name} has {len(dists)} distributions; expected 1 or {width} "
                    f"(one per {'joint' if name == 'friction_scale' else 'body'})"
                )
            return np.column_stack([dd.sample(rng, B) for dd in dists])

        mass = draw("mass_scale", n_bodies)
        inertia = draw("inertia_scale", n_bodies) if "inertia_scale" in self._d else mass.copy()
        friction = draw("friction_scale", n_joints)
        payload = self._d["payload_mass"][0].sample(rng, B)
        return ParameterTable(mass, inertia, friction, payload, seed=seed)

    def plants(self, nominal: Any, table: ParameterTable) -> list[Any]:
        """``[nominal.perturbed(**table.row(i)) for i in range(len(table))]``."""
        return [nominal.perturbed(**table.row(i)) for i in range(len(table))]
