"""The 0.1 module paths still import (the moved module itself) and warn where it now lives."""

import importlib
import sys

import pytest

import puma_fuzzy
from puma_fuzzy._compat import MOVED, SHADOWED


@pytest.mark.parametrize("old", sorted(set(MOVED) - set(SHADOWED)))
def test_old_module_path_is_the_new_module_with_a_warning(old):
    sys.modules.pop(f"puma_fuzzy.{old}", None)
    with pytest.warns(DeprecationWarning, match=rf"puma_fuzzy\.{old} moved to {MOVED[old]}"):
        mod = importlib.import_module(f"puma_fuzzy.{old}")
    assert mod is importlib.import_module(MOVED[old])


def test_old_module_attribute_warns(monkeypatch):
    monkeypatch.delattr(puma_fuzzy, "batch", raising=False)  # set by an earlier import
    with pytest.warns(DeprecationWarning, match="puma_fuzzy.batch moved to puma_fuzzy.sim.batch"):
        assert puma_fuzzy.batch.simulate_batch is puma_fuzzy.simulate_batch


def test_unknown_attribute_is_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        puma_fuzzy.nonexistent  # noqa: B018


@pytest.mark.parametrize("old", SHADOWED)
def test_old_module_named_like_a_function_keeps_the_function(old):
    mod = importlib.import_module(f"puma_fuzzy.{old}")
    assert mod is importlib.import_module(MOVED[old])
    assert callable(getattr(puma_fuzzy, old)) and not isinstance(
        getattr(puma_fuzzy, old), type(mod)
    )


def test_deprecations_name_the_release_that_removes_them(puma):
    from puma_fuzzy._compat import REMOVED_IN

    assert REMOVED_IN == "0.3.0"
    sys.modules.pop("puma_fuzzy.batch", None)
    with pytest.warns(DeprecationWarning, match=r"removed in 0\.3\.0"):
        importlib.import_module("puma_fuzzy.batch")
    removed = r"quiet.*deprecated since 0\.2\.0 and removed in 0\.3\.0"
    with pytest.warns(DeprecationWarning, match=removed):
        puma_fuzzy.simulate(
            puma,
            puma_fuzzy.classical_ctc(puma),
            puma_fuzzy.PaperTrajectory(),
            0.01,
            1e-3,
            quiet=True,
        )


def test_version_is_0_2_0_in_the_package_the_metadata_file_and_the_cli(capsys):
    import re
    from pathlib import Path

    from puma_fuzzy.cli import main

    pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
    declared = re.search(r'^version = "([^"]+)"', pyproject.read_text(), re.MULTILINE)
    assert declared is not None and declared.group(1) == puma_fuzzy.__version__
    assert puma_fuzzy.__version__ == "0.2.0"
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == "puma-fuzzy 0.2.0"


def test_the_base_classes_moved_and_their_old_path_warns():
    import puma_fuzzy as pf
    from puma_fuzzy import contracts
    from puma_fuzzy.control import base

    for name in ("Controller", "GainScheduler"):
        with pytest.warns(
            DeprecationWarning, match=f"contracts.{name} moved to puma_fuzzy.control.base"
        ):
            old = getattr(contracts, name)
        assert old is getattr(base, name) is getattr(pf, name)
    with pytest.raises(AttributeError, match="no attribute 'Nothing'"):
        contracts.Nothing  # noqa: B018
