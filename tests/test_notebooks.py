"""Notebooks in notebooks/ run top to bottom, headless, offline; committed without outputs.

They run under the kernel's default matplotlib backend (inline), as a user's Jupyter does,
and every cell that draws a figure must show it: an ``image/png`` output.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))
NAMES = [p.stem for p in NOTEBOOKS]
CELL_TIMEOUT = 120  # s: each notebook runs in a few seconds here; a cell past 2 min fails


# a cell that draws a figure: plt.show(), a plot_ function or method, a result's .plot(), or
# the gain explorer's snapshot()
PLOTTING = re.compile(r"plt\.show\(\)|\bplot_\w+\(|\.plot\(\)|\.snapshot\(\)")


def test_the_notebooks_exist():
    assert NAMES == [
        "01_quickstart",
        "02_paper",
        "03_fuzzy_scheduler",
        "04_robustness",
        "05_other_robot",
        "06_tuned_study",
        "07_gain_explorer",
    ]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=NAMES)
def test_notebook_is_committed_without_outputs(path):
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, (
                f"{path.name} holds outputs; clear them before committing"
            )


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True
    except OSError:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        return False


@pytest.mark.notebook
@pytest.mark.parametrize("path", NOTEBOOKS, ids=NAMES)
def test_notebook_executes(path, tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    # The kernel runs in a scratch directory and imports this checkout of puma_fuzzy.
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p)
    )
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's default: inline
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=CELL_TIMEOUT,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()  # raises CellExecutionError with the traceback of a failing cell
    text = "\n".join(
        o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs
    )
    assert "Traceback" not in text
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code" or not PLOTTING.search(cell.source):
            continue
        images = [o for o in cell.outputs if "image/png" in o.get("data", {})]
        assert images, f"{path.name} cell {i} draws a figure but shows none:\n{cell.source}"
    pids = [int(m) for m in re.findall(r"server pid (\d+)", text)]
    if path.stem == "01_quickstart":
        assert pids, "the quick start shows a live viewer and prints its server pid"
    # The kernel has ended: its meshcat server must be gone with it.
    for pid in pids:
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not _gone(pid):
            time.sleep(0.05)
        assert _gone(pid), f"meshcat server {pid} outlived the kernel of {path.name}"
