"""The arm as a person sees it: Debian's chromium (headless, software WebGL) via Playwright.

Checks, on the live viewer and on the exported HTML (file://):
- the robot is drawn: where the arm is on screen, the canvas differs clearly from
  the same scene with the arm hidden;
- the animation moves: frames at two times of the timeline differ.
Screenshots go to test-artifacts/browser/. Without chromium these tests skip locally
and fail under CI=true. Never run ``playwright install``: the system chromium is used.
"""

from __future__ import annotations

import io
import os
import types
from pathlib import Path

import numpy as np
import pytest
from conftest import IN_CI

from puma_fuzzy.viz import viewer as V
from puma_fuzzy.viz._meshcat_server import MeshcatServer

pytestmark = pytest.mark.browser

REPO = Path(__file__).resolve().parent.parent
ARTIFACTS = REPO / "test-artifacts" / "browser"
CHROMIUM = os.environ.get("PUMA_FUZZY_CHROMIUM", "/usr/bin/chromium")
FLAGS = [
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-sandbox",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
]
SIZE = {"width": 800, "height": 600}


def _missing_browser() -> str | None:
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "Playwright for Python is not installed (pip install playwright)"
    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        return f"no chromium at {CHROMIUM} (apt-get install chromium, or set PUMA_FUZZY_CHROMIUM)"
    return None


@pytest.fixture(scope="module")
def context(tmp_path_factory):
    """A fresh chromium profile, headless with SwiftShader WebGL; nothing from the network."""
    missing = _missing_browser()
    if missing:
        if IN_CI:
            pytest.fail(f"browser tests need chromium under CI=true: {missing}")
        pytest.skip(missing)
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")),
            executable_path=CHROMIUM,
            headless=True,
            args=FLAGS,
            viewport=SIZE,
        )
        yield ctx
        ctx.close()


@pytest.fixture
def page(context):
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    yield page
    page.close()
    assert not errors, f"JavaScript errors in the viewer: {errors}"


def motion(nq: int, seed: int, T: int = 301, t_final: float = 2.0):
    """A large smooth motion (rad): desired q_d and a lagging actual q."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, t_final, T)
    q_d = rng.uniform(0.8, 1.4, nq) * np.sin(np.pi * t[:, None] / t_final)
    q = q_d - 0.25 * np.sin(np.pi * t[:, None] / t_final) ** 2
    return types.SimpleNamespace(t=t, q=q, q_d=q_d, meta={})


# ----------------------------------------------------------------------- page helpers


def wait_for_scene(page, n_clips: int) -> None:
    page.wait_for_function(
        "n => window.viewer && viewer.animator && viewer.animator.actions.length === n",
        arg=n_clips,
        timeout=30_000,
    )


def frame_at(page, time_s: float, name: str) -> np.ndarray:
    """Pause the timeline at ``time_s`` (scene s), render, screenshot -> (H, W, 3) uint8."""
    from PIL import Image

    # the page's player starts the clip once it has hooked meshcat's animation (its state
    # leaves "none"): pausing before that would be undone by its autoplay
    page.wait_for_function(
        "() => !window.puma_fuzzy_player || window.puma_fuzzy_player.state !== 'none'",
        timeout=10_000,
    )
    page.evaluate(
        """t => new Promise(done => {
            viewer.animator.pause();
            viewer.animator.seek(t);
            viewer.set_dirty();
            requestAnimationFrame(() => requestAnimationFrame(done));
        })""",
        time_s,
    )
    png = page.screenshot(path=str(ARTIFACTS / f"{name}.png"))
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def screenshot(page, name: str) -> np.ndarray:
    """The page as it is now (no seek, no pause) -> (H, W, 3) uint8; saved as an artifact."""
    from PIL import Image

    png = page.screenshot(path=str(ARTIFACTS / f"{name}.png"))
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def set_visible(page, path: list[str], visible: bool) -> None:
    page.evaluate(
        """([path, visible]) => new Promise(done => {
            viewer.scene_tree.find(path).object.visible = visible;
            viewer.set_dirty();
            requestAnimationFrame(() => requestAnimationFrame(done));
        })""",
        [path, visible],
    )


def screen_box(page, path: list[str]) -> tuple[int, int, int, int]:
    """Pixel box (x0, y0, x1, y1) of the node's world bounding box as the camera sees it."""
    box = page.evaluate(
        """path => {
            const THREE = MeshCat.THREE;
            const obj = viewer.scene_tree.find(path).object;
            obj.updateMatrixWorld(true);
            viewer.camera.updateMatrixWorld(true);
            const b = new THREE.Box3().setFromObject(obj);
            const canvas = viewer.renderer.domElement.getBoundingClientRect();
            let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
            for (const x of [b.min.x, b.max.x]) for (const y of [b.min.y, b.max.y])
            for (const z of [b.min.z, b.max.z]) {
                const p = new THREE.Vector3(x, y, z).project(viewer.camera);
                const px = canvas.left + (p.x + 1) / 2 * canvas.width;
                const py = canvas.top + (1 - p.y) / 2 * canvas.height;
                x0 = Math.min(x0, px); x1 = Math.max(x1, px);
                y0 = Math.min(y0, py); y1 = Math.max(y1, py);
            }
            return [x0, y0, x1, y1];
        }""",
        path,
    )
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    return max(0, x0), max(0, y0), min(SIZE["width"], x1), min(SIZE["height"], y1)


def changed(a: np.ndarray, b: np.ndarray, box=None, level: int = 30) -> tuple[int, float]:
    """Pixels whose colour differs by more than ``level`` (of 255): count and fraction."""
    if box is not None:
        x0, y0, x1, y1 = box
        a, b = a[y0:y1, x0:x1], b[y0:y1, x0:x1]
    diff = np.abs(a.astype(int) - b.astype(int)).max(axis=-1) > level
    return int(diff.sum()), float(diff.mean()) if diff.size else 0.0


def assert_arm_drawn(page, group: str, time_s: float, name: str) -> np.ndarray:
    """The arm of ``group`` shows where its bounding box projects; return the frame."""
    shown = frame_at(page, time_s, f"{name}-arm")
    box = screen_box(page, ["meshcat", group, "arm"])
    assert box[2] - box[0] > 20 and box[3] - box[1] > 20, f"arm box {box} is off screen"
    set_visible(page, ["meshcat", group, "arm"], False)
    empty = frame_at(page, time_s, f"{name}-arm-hidden")
    set_visible(page, ["meshcat", group, "arm"], True)
    n, frac = changed(shown, empty, box)
    assert n > 400 and frac > 0.05, f"{group!r}: {n} pixels ({frac:.1%}) of box {box} changed"
    n_out, _ = changed(shown, empty)
    assert n_out - n < 0.1 * n, "hiding the arm changed pixels far from where the arm is"
    return shown


# ----------------------------------------------------------------------------- tests


def test_exported_html_draws_and_animates_the_arm(page, puma, tmp_path):
    result = motion(puma.nq, seed=3)
    out = V.export_html(result, tmp_path / "arm.html", puma, fps=30.0)
    page.goto(out.as_uri())
    n_geoms = len(puma.visual_model.geometryObjects)
    wait_for_scene(page, 2 * n_geoms)  # arm + ghost
    assert page.evaluate("viewer.animator.duration") == pytest.approx(2.0, abs=1e-6)
    start = assert_arm_drawn(page, "robot", 0.0, "html")
    middle = frame_at(page, 1.0, "html-t1.0")
    n, frac = changed(start, middle)
    assert n > 1000, f"the animation did not move: {n} pixels ({frac:.2%}) changed"
    # The translucent ghost is drawn too (hide it: pixels change).
    set_visible(page, ["meshcat", "robot", "ghost"], False)
    no_ghost = frame_at(page, 1.0, "html-t1.0-no-ghost")
    assert changed(middle, no_ghost, level=10)[0] > 200


def test_exported_comparison_shows_both_arms_side_by_side(page, puma, tmp_path):
    ctc, flc = motion(puma.nq, seed=4), motion(puma.nq, seed=5)
    out = V.export_html([ctc, flc], tmp_path / "compare.html", puma, labels=["CTC", "FLC"])
    page.goto(out.as_uri())
    wait_for_scene(page, 4 * len(puma.visual_model.geometryObjects))
    a = assert_arm_drawn(page, "CTC", 0.5, "compare-ctc")
    assert_arm_drawn(page, "FLC", 0.5, "compare-flc")
    box_ctc, box_flc = screen_box(page, ["meshcat", "CTC"]), screen_box(page, ["meshcat", "FLC"])
    assert abs((box_ctc[0] + box_ctc[2]) - (box_flc[0] + box_flc[2])) / 2 > 100  # apart
    b = frame_at(page, 1.0, "compare-t1.0")  # the motion is symmetric about t = 1 s
    assert changed(a, b)[0] > 1000


def test_live_viewer_draws_animates_and_closes(page, puma):
    server = MeshcatServer()
    try:
        viewer = V.Viewer(server=server, timeout=10.0)
        viewer.animate(motion(puma.nq, seed=6), puma, fps=30.0)
        assert viewer.url.startswith("http://127.0.0.1:")
        page.goto(viewer.url)
        wait_for_scene(page, 2 * len(puma.visual_model.geometryObjects))
        viewer.wait_for_browser(timeout=5.0)
        assert viewer.n_browsers() == 1
        start = assert_arm_drawn(page, "robot", 0.0, "live")
        later = frame_at(page, 1.2, "live-t1.2")
        assert changed(start, later)[0] > 1000
        image = viewer.capture_image(timeout=10.0)  # asked through the server, drawn by chromium
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
        assert image[..., :3].std() > 5  # not a blank frame
        # A live update reaches the page: show() redraws the arm at another configuration.
        viewer.show(puma, [1.0, -0.5, 1.2])
        page.wait_for_function("() => viewer.animator.actions.length === 0", timeout=10_000)
        port = server.web_port
    finally:
        server.stop()
    assert not server.running
    page.wait_for_timeout(200)
    assert (
        page.evaluate(
            "url => fetch(url).then(() => 'open', () => 'closed')",
            f"http://127.0.0.1:{port}/static/",
        )
        == "closed"
    )


def advance_past(page, text: str, timeout: float = 15_000) -> None:
    """Wait until the time readout shows something else than ``text``.

    Software WebGL on a loaded machine can take a few hundred ms a frame: no fixed sleep.
    """
    page.wait_for_function(
        "t => document.getElementById('pf-time').textContent !== t", arg=text, timeout=timeout
    )


def overlay_text(page) -> dict:
    return page.evaluate(
        """() => ({
            title: document.getElementById("pf-title").textContent,
            legend: [...document.querySelectorAll("#pf-legend li")].map(li => li.textContent),
            time: document.getElementById("pf-time").textContent,
            tags: [...document.querySelectorAll(".pf-tag")]
                .filter(d => d.style.display !== "none").map(d => d.textContent),
        })"""
    )


def test_exported_page_explains_itself(page, puma, tmp_path):
    """Title, legend, arm names and a time readout that advances while the clip plays."""
    ctc, flc = motion(puma.nq, seed=7, t_final=4.0), motion(puma.nq, seed=8, t_final=4.0)
    out = V.export_html(
        [ctc, flc], tmp_path / "explained.html", puma, labels=["CTC", "Fuzzy CTC"], speed=1.0
    )
    page.goto(out.as_uri())
    wait_for_scene(page, 4 * len(puma.visual_model.geometryObjects))
    page.wait_for_function("() => document.querySelectorAll('.pf-tag').length === 2")
    first = overlay_text(page)
    advance_past(page, first["time"])
    second = overlay_text(page)
    page.screenshot(path=str(ARTIFACTS / "explained.png"))
    assert "CTC vs Fuzzy CTC" in first["title"]
    legend = " | ".join(first["legend"])
    for words in (
        "arms: the simulated motion q(t)",
        "ghost: the desired motion q_d(t)",
        "actual q(t)",
        "desired q_d(t)",
        "floor grid",
    ):
        assert words in legend
    assert sorted(second["tags"]) == ["CTC", "Fuzzy CTC"]
    assert first["time"].startswith("t = ") and "playing" in first["time"]
    assert first["time"] != second["time"], "the time readout does not advance while playing"
    t1, t2 = (float(x["time"].split()[2]) for x in (first, second))
    assert 0.0 < (t2 - t1) % 4.0 < 3.0  # forward (it loops every 4 s)
    # Scrubbing while paused moves the readout too.
    frame_at(page, 2.5, "explained-t2.5")
    assert overlay_text(page)["time"].startswith("t = 2.50 s of 4.00 s (paused")


def test_live_page_has_the_overlay(page, puma):
    server = MeshcatServer()
    try:
        viewer = V.Viewer(server=server, timeout=10.0)
        viewer.animate(motion(puma.nq, seed=9), puma, title="live CTC run")
        page.goto(viewer.url)
        wait_for_scene(page, 2 * len(puma.visual_model.geometryObjects))
        page.wait_for_function(
            "() => document.getElementById('pf-title').textContent === 'live CTC run'"
        )
        page.wait_for_function(
            "() => document.getElementById('pf-time').textContent.startsWith('t = ')"
        )
        assert len(overlay_text(page)["legend"]) == 5
        # The live viewer plays by itself too, with the page's own player.
        page.wait_for_function("() => puma_fuzzy_player.state === 'playing'")
        assert player_state(page)["controls"]
        advance_past(page, player_state(page)["time"])
    finally:
        server.stop()


def player_state(page) -> dict:
    return page.evaluate(
        """() => ({
            state: puma_fuzzy_player.state,
            loops: puma_fuzzy_player.loops,
            time: document.getElementById("pf-time").textContent,
            button: document.getElementById("pf-play").textContent,
            controls: !document.getElementById("pf-controls").hidden,
            scrub: Number(document.getElementById("pf-scrub").value),
        })"""
    )


def readout_time(page) -> float:
    return float(player_state(page)["time"].split()[2])


def test_exported_page_plays_by_itself_and_has_its_own_player(page, puma, tmp_path):
    """No click: it plays and loops; pause button, scrubber, speed, space bar, Replay."""
    out = V.export_html(motion(puma.nq, seed=10, t_final=1.0), tmp_path / "player.html", puma)
    page.goto(out.as_uri())
    wait_for_scene(page, 2 * len(puma.visual_model.geometryObjects))
    # It plays through the end and starts again without anyone touching the page.
    page.wait_for_function("() => puma_fuzzy_player.loops >= 1", timeout=20_000)
    first = player_state(page)
    assert first["controls"] and first["state"] == "playing" and "Pause" in first["button"]
    advance_past(page, first["time"])  # the readout goes on after a loop
    assert player_state(page)["state"] == "playing"
    assert "(playing, 1x speed)" in first["time"]
    # The page's own button pauses it: the readout stands still.
    page.click("#pf-play")
    paused = player_state(page)
    assert paused["state"] == "paused" and "Play" in paused["button"]
    page.wait_for_timeout(300)
    assert player_state(page)["time"] == paused["time"]
    assert "(paused, 1x speed)" in paused["time"]
    # The scrubber moves the arm and the readout.
    before = frame_at(page, (t := readout_time(page)), "player-before-scrub")
    target = 0.9 if t < 0.5 else 0.1  # of the clip's 1 s
    box = page.locator("#pf-scrub").bounding_box()
    page.mouse.click(box["x"] + target * box["width"], box["y"] + box["height"] / 2)
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    assert readout_time(page) == pytest.approx(target, abs=0.1)
    assert player_state(page)["state"] == "paused"
    after = screenshot(page, "player-after-scrub")
    assert changed(before, after, screen_box(page, ["meshcat", "robot"]))[0] > 1000
    # A speed choice: the readout says it and meshcat's mixer runs at it.
    page.select_option("#pf-speed", "0.25")
    page.wait_for_function("() => document.getElementById('pf-time').textContent.includes('0.25x')")
    assert page.evaluate("viewer.animator.mixer.timeScale") == pytest.approx(0.25)
    # The space bar toggles play (focus on the page, not on a control).
    page.evaluate("() => document.activeElement && document.activeElement.blur()")
    page.keyboard.press("Space")
    assert player_state(page)["state"] == "playing"
    page.keyboard.press("Space")
    assert player_state(page)["state"] == "paused"
    # Loop off: it stops at the last frame and offers a replay.
    page.click("#pf-loop")
    page.evaluate("() => puma_fuzzy_player.seek(0.85)")
    page.click("#pf-play")
    page.wait_for_function("() => puma_fuzzy_player.state === 'ended'", timeout=10_000)
    end = player_state(page)
    assert end["time"].startswith("t = 1.00 s of 1.00 s (ended") and "Replay" in end["button"]
    page.click("#pf-play")
    again = player_state(page)
    assert again["state"] == "playing" and readout_time(page) < 0.5
