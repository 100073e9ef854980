"""Every ```python block of README.md and docs/*.md runs as written.

The blocks of one page run in order in one namespace, as a reader who types them in would,
in a subprocess (scratch directory, Agg backend, a timeout). A block that cannot run here
(it needs a browser, or only illustrates) is preceded by the line ``<!-- no-run -->``; it
must still compile, and such blocks stay few.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
NO_RUN = "<!-- no-run -->"
TIMEOUT = 180  # s per page; every page runs in a few seconds here
FENCE = re.compile(r"^```python[^\n]*\n(.*?)^```", re.M | re.S)
# Pages being rewritten elsewhere: skipped (with the reason) until their rewrite lands;
# take them out of this table then. (batch.md's first block also runs 1000 plants for 10 s.)
pytestmark = pytest.mark.slow  # runs every block of the docs (about 20 s)

PENDING: dict[str, str] = {}  # page name -> why its blocks are skipped for now


def blocks(page: Path) -> list[tuple[int, str, bool]]:
    """(line number, code, runs) of each ```python block of ``page``."""
    text = page.read_text(encoding="utf-8")
    out = []
    for m in FENCE.finditer(text):
        before = text[: m.start()].rstrip("\n").splitlines()
        marked = bool(before) and before[-1].strip() == NO_RUN
        out.append((text.count("\n", 0, m.start()) + 2, m.group(1), not marked))
    return out


RUNNER = textwrap.dedent(
    """
    import json, sys, traceback
    import matplotlib
    matplotlib.use("Agg")
    blocks = json.loads(sys.stdin.read())
    namespace = {"__name__": "__main__"}
    for line, code in blocks:
        try:
            exec(compile(code, f"{PAGE}:{line}", "exec"), namespace)
        except BaseException:
            print(f"block at line {line} failed:", file=sys.stderr)
            traceback.print_exc()
            sys.exit(1)
    """
)


def test_pages_have_python_blocks():
    counts = {p.name: len(blocks(p)) for p in PAGES}
    assert counts["README.md"] >= 2
    total = sum(counts.values())
    skipped = sum(not runs for p in PAGES for _, _, runs in blocks(p))
    assert skipped <= max(2, total // 5), f"{skipped} of {total} blocks marked {NO_RUN}"


@pytest.mark.parametrize(
    "page",
    [
        pytest.param(p, marks=pytest.mark.skip(reason=PENDING[p.name])) if p.name in PENDING else p
        for p in PAGES
    ],
    ids=[p.name for p in PAGES],
)
def test_code_blocks_run(page, tmp_path):
    found = blocks(page)
    for line, code, _ in found:  # every block compiles, marked ones too
        compile(code, f"{page.name}:{line}", "exec")
    todo = [(line, code) for line, code, runs in found if runs]
    if not todo:
        pytest.skip(f"{page.name} has no runnable python block")
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    proc = subprocess.run(
        [sys.executable, "-c", RUNNER.replace("{PAGE}", page.name)],
        input=json.dumps(todo),
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=TIMEOUT,
    )
    assert proc.returncode == 0, f"{page.name}: {proc.stderr[-4000:]}"
