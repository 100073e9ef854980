"""Plots of sets, aggregate and response return Axes holding the expected artists."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from puma_fuzzy import FuzzyError, paper_fis, zhao_fis
from puma_fuzzy.fuzzy import (
    FuzzySystem,
    FuzzyVariable,
    Rule,
    plot_aggregate,
    plot_response,
    plot_variable,
)


def test_plot_variable_draws_every_set():
    fis = paper_fis()
    ax = plot_variable(fis.inputs[0])
    assert [line.get_label() for line in ax.lines] == ["N", "SN", "Z", "SP", "P"]
    x, y = ax.lines[2].get_data()
    np.testing.assert_allclose(y[np.argmin(np.abs(x))], 1.0)


def test_plot_aggregate_marks_the_crisp_output():
    fis = paper_fis()
    _, ax = plt.subplots()
    assert plot_aggregate(fis, [1.0], ax=ax) is ax
    crisp = [line for line in ax.lines if line.get_linestyle() == "--"][0]
    assert crisp.get_xdata()[0] == pytest.approx(5 / 6)


def test_plot_response_curve_and_map():
    ax = plot_response(paper_fis())
    x, u = ax.lines[0].get_data()
    assert u[0] == pytest.approx(-5 / 6) and u[-1] == pytest.approx(5 / 6)
    ax = plot_response(zhao_fis("kp"), n=84)
    assert ax.images[0].get_array().shape == (21, 21)


def test_plot_response_refuses_three_inputs():
    v = [
        FuzzyVariable(
            f"x{i}",
            (-1, 1),
            {
                "a": paper_fis().inputs[0].sets["Z"],
                "b": paper_fis().inputs[0].sets["P"],
                "c": paper_fis().inputs[0].sets["N"],
                "d": paper_fis().inputs[0].sets["SP"],
                "e": paper_fis().inputs[0].sets["SN"],
            },
        )
        for i in range(3)
    ]
    fis = FuzzySystem(v, paper_fis().output, [Rule({"x0": "a"}, "Z")], empty_value=0.0)
    with pytest.raises(FuzzyError, match="1 or 2 inputs"):
        plot_response(fis)
