"""Ready-made fuzzy systems: the paper's single-input system and Zhao's 7 x 7 tables."""

from __future__ import annotations

import numpy as np

from ..errors import FuzzyError
from .sets import Triangular, triangular_partition
from .system import FuzzySystem, FuzzyVariable, Rule, rules_from_table

#: the paper's five sets (Fig. 2): negative, small negative, zero, small positive, positive
PAPER_SETS = ("N", "SN", "Z", "SP", "P")

#: Zhao, Tomizuka & Isaka (1993), seven sets of e and de
ZHAO_SETS = ("NB", "NM", "NS", "ZO", "PS", "PM", "PB")

#: Zhao et al. (1993) Table I, rules for K'p (rows: e, columns: de; B big, S small)
ZHAO_KP_TABLE = (
    ("B", "B", "B", "B", "B", "B", "B"),
    ("S", "B", "B", "B", "B", "B", "S"),
    ("S", "S", "B", "B", "B", "S", "S"),
    ("S", "S", "S", "B", "S", "S", "S"),
    ("S", "S", "B", "B", "B", "S", "S"),
    ("S", "B", "B", "B", "B", "B", "S"),
    ("B", "B", "B", "B", "B", "B", "B"),
)

#: Zhao et al. (1993) Table II, rules for K'd
ZHAO_KD_TABLE = (
    ("S", "S", "S", "S", "S", "S", "S"),
    ("B", "B", "S", "S", "S", "B", "B"),
    ("B", "B", "B", "S", "B", "B", "B"),
    ("B", "B", "B", "B", "B", "B", "B"),
    ("B", "B", "B", "S", "B", "B", "B"),
    ("B", "B", "S", "S", "S", "B", "B"),
    ("S", "S", "S", "S", "S", "S", "S"),
)


def paper_sets(peak: float = 0.5) -> dict[str, Triangular]:
    """Return the paper's five sets on [-1, 1] with the SN/SP peaks at -+``peak``.

    N = (-1, -1, -peak) and P = (peak, 1, 1) are shoulders, SN = (-1, -peak, 0),
    Z = (-peak, 0, peak), SP = (0, peak, 1): every foot lies at a neighbouring peak, so the
    memberships sum to 1 everywhere. ``peak = 0.5`` is the even partition of Fig. 2.

    Raises:
        FuzzyError: ``peak`` not a real number with 0 < peak < 1.

    """
    if (
        isinstance(peak, bool)
        or not isinstance(peak, (int, float, np.integer, np.floating))
        or not 0.0 < float(peak) < 1.0
    ):
        raise FuzzyError(
            f"peak (the SN/SP peaks at -+peak on [-1, 1]) must be a real number with "
            f"0 < peak < 1; got {peak!r}: give e.g. peak=0.5 (the even partition)"
        )
    p = float(peak)
    return {
        "N": Triangular(-1.0, -1.0, -p),
        "SN": Triangular(-1.0, -p, 0.0),
        "Z": Triangular(-p, 0.0, p),
        "SP": Triangular(0.0, p, 1.0),
        "P": Triangular(p, 1.0, 1.0),
    }


def paper_fis(peak: float = 0.5, **options) -> FuzzySystem:
    """Build the paper's fuzzy system: input x and output u on [-1, 1], five rules.

    Sets N, SN, Z, SP, P on x and on u (:func:`paper_sets`): triangles peaking at -1,
    -peak, 0, peak, 1 with feet at the neighbouring peaks (N and P are shoulders); the
    paper's Fig. 2 is ``peak = 0.5``. Rules "if x is S then u is S", max-min inference,
    centroid. u(x) is odd, increasing, and u(+-1) = +-(2 + peak)/3 (the centroid of the
    clipped shoulder P = Triangular(peak, 1, 1); 5/6 for peak = 0.5). ``options`` go to
    :class:`FuzzySystem` (e.g. ``n_points=201``).

    Raises:
        FuzzyError: ``peak`` not in (0, 1).

    """
    x = FuzzyVariable("x", (-1.0, 1.0), paper_sets(peak))
    u = FuzzyVariable("u", (-1.0, 1.0), paper_sets(peak))
    rules = [Rule({"x": s}, s) for s in PAPER_SETS]
    return FuzzySystem([x], u, rules, **options)


def zhao_fis(gain: str, *, and_method: str = "min", **options) -> FuzzySystem:
    """Zhao et al. (1993) two-input system for a normalised gain factor in [0, 1].

    Inputs e and de on [-1, 1], seven evenly spaced triangles each (outer ones shoulders);
    output on [0, 1] with sets S = Triangular(0, 0, 1) and B = Triangular(0, 1, 1); rules
    from Table I (``gain="kp"``) or Table II (``gain="kd"``). The output spans [1/3, 2/3]
    (centroids of S alone and B alone).

    ``and_method`` fires the rule "e is A and de is B" with min(mu_A, mu_B) (``"min"``,
    the default) or mu_A mu_B (``"prod"``, as the public reimplementations of these tables
    do); implication min, aggregation max, centroid either way.

    Raises:
        FuzzyError: unknown ``gain`` or ``and_method``.

    """
    tables = {"kp": ZHAO_KP_TABLE, "kd": ZHAO_KD_TABLE}
    if gain not in tables:
        raise FuzzyError(f"gain must be 'kp' or 'kd'; got {gain!r}")
    e = FuzzyVariable("e", (-1.0, 1.0), triangular_partition(ZHAO_SETS))
    de = FuzzyVariable("de", (-1.0, 1.0), triangular_partition(ZHAO_SETS))
    k = FuzzyVariable(
        f"{gain}_factor", (0.0, 1.0), {"S": Triangular(0, 0, 1), "B": Triangular(0, 1, 1)}
    )
    return FuzzySystem(
        [e, de], k, rules_from_table(e, de, tables[gain]), and_method=and_method, **options
    )
