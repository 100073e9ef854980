"""Sizing and count arguments of compare and monte_carlo are checked before any run."""

from __future__ import annotations

import numpy as np
import pytest

from puma_fuzzy.control.controllers import fuzzy_ctc
from puma_fuzzy.errors import ConfigurationError
from puma_fuzzy.sim.scenarios import get_scenario
from puma_fuzzy.studies.compare import compare, equal_peak_scale
from puma_fuzzy.studies.monte_carlo import MAX_PLANTS, monte_carlo
from puma_fuzzy.studies.uncertainty import PlantUncertainty, Uniform


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"controllers": []}, r"controllers is empty; give at least one of \['ctc'"),
        ({"controllers": ()}, "controllers is empty"),
        ({"scenarios": []}, "scenarios is empty; give at least one of the names"),
        ({"controllers": "ctc"}, r"controllers must be a list of names, e.g. \['ctc', 'fuzzy'\]"),
        ({"scenarios": "paper"}, r"scenarios must be a list of names, e.g. \['paper'\]"),
        ({"controllers": ["ctc", 3]}, "controllers must hold names"),
        ({"controllers": ["ctc", "fuzzy", "ctc"]}, r"lists \['ctc'\] more than once"),
        ({"scenarios": ["paper", "mass", "paper"]}, r"lists \['paper'\] more than once"),
    ],
)
def test_compare_refuses_empty_or_malformed_lists(kwargs, match):
    with pytest.raises(ConfigurationError, match=match):
        compare(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"lo": 0.0}, "lo must be finite and > 0"),
        ({"hi": float("nan")}, "hi must be finite and > 0"),
        ({"lo": 2.0, "hi": 1.0}, "need lo < hi"),
        ({"iterations": 2.5}, r"iterations must be an integer in \[0, 60\]"),
        ({"iterations": 10**6}, r"iterations must be in \[0, 60\]"),
        ({"target_peak": [1.0, -1.0, 2.0]}, "target_peak must be a 1-D array of peak torques > 0"),
    ],
)
def test_equal_peak_scale_checks_its_numbers(kwargs, match):
    args = {"target_peak": np.ones(3), **kwargs}
    target = args.pop("target_peak")
    with pytest.raises(ConfigurationError, match=match):
        equal_peak_scale(get_scenario("paper"), None, None, target, **args)


@pytest.mark.parametrize(
    ("n_plants", "extra", "match"),
    [
        (2.5, {}, "n_plants must be an integer; got 2.5"),
        (3.0, {}, r"n_plants must be an integer; got 3.0 \(use 3\)"),
        (True, {}, "n_plants must be an integer; got True"),
        ("3", {}, "n_plants must be an integer; got '3'"),
        (0, {}, r"n_plants must be in \[1, 20000\]; got 0"),
        (MAX_PLANTS + 1, {}, r"n_plants must be in \[1, 20000\]; got 20001.*several studies"),
        (2, {"seed": 1.5}, "seed must be an integer; got 1.5"),
        (2, {"seed": -1}, "seed must be >= 0"),
        (2, {"log_every": 2.5}, "log_every must be an integer; got 2.5"),
    ],
)
def test_monte_carlo_counts_are_whole_numbers_in_range(puma, n_plants, extra, match):
    args = {"seed": 0, **extra}
    unc = PlantUncertainty(mass_scale=Uniform(0.9, 1.1))
    with pytest.raises(ConfigurationError, match=match):
        monte_carlo(puma, fuzzy_ctc(puma), "paper", 0.1, 1e-3, unc, n_plants, **args)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            dict(arms=("kuka",)),
            r"arms must be one or more distinct names of \['puma', 'ur5'\]; got \('kuka',\)",
        ),
        (dict(arms=("puma", "puma")), r"distinct names .*got \('puma', 'puma'\)"),
        (dict(front_trials=0), "front_trials"),
        (dict(sweep_plants=-1), "sweep_plants"),
    ],
)
def test_study_settings_name_the_bad_value(kwargs, match):
    from puma_fuzzy.studies.study import StudySettings

    with pytest.raises(ConfigurationError, match=match):
        StudySettings(**kwargs)
