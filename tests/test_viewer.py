"""meshcat viewer: scene contents against yourdfpy, playback sampling, errors, server lifetime.

No browser here (see test_browser.py). The offline viewer records the exact meshcat
commands a browser would replay; the live server is checked at the socket level.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
import time
import types
from pathlib import Path

import numpy as np
import pytest

import puma_fuzzy
from puma_fuzzy.errors import (
    ConfigurationError,
    InputError,
    MissingDependencyError,
    ViewerError,
)
from puma_fuzzy.viz import viewer as V
from puma_fuzzy.viz._meshcat_server import MeshcatServer

REPO = Path(__file__).resolve().parent.parent


def fake_result(nq: int, T: int = 401, t_final: float = 2.0, seed: int = 0, label=None):
    """A SimulationResult-shaped object with a large, smooth motion (rad)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, t_final, T)
    amp = rng.uniform(0.5, 1.2, nq)
    q_d = amp * np.sin(np.pi * t[:, None] / t_final)
    q = q_d + 0.15 * np.sin(3.0 * t)[:, None]
    meta = {"controller": label} if label else {}
    return types.SimpleNamespace(t=t, q=q, q_d=q_d, meta=meta)


@pytest.fixture(scope="module")
def ur5():
    example_robot_data = pytest.importorskip("example_robot_data")
    return example_robot_data.load("ur5")


@pytest.fixture(scope="module")
def puma_urdf():
    yourdfpy = pytest.importorskip("yourdfpy")
    return yourdfpy.URDF.load(str(puma_fuzzy.PUMA_URDF), load_meshes=False, build_scene_graph=True)


def _animations(commands):
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    return {a["path"]: a["clip"] for a in anim["animations"]}


def _track(clip, name):
    (track,) = [tr for tr in clip["tracks"] if tr["name"] == "." + name]
    return track["keys"]


def _rotation_of_quat_xyzw(x, y, z, w):
    """Rotation matrix of a unit quaternion (x, y, z, w) (three.js order), written out."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


# ------------------------------------------------------------------ lazy, optional


def test_importing_the_toolkit_does_not_import_meshcat():
    code = "import sys, puma_fuzzy; print('meshcat' in sys.modules, 'zmq' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        check=True,
    )
    assert out.stdout.split() == ["False", "False"]


def test_missing_meshcat_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "meshcat", None)
    with pytest.raises(MissingDependencyError, match=r"pip install 'meshcat"):
        V.Viewer(live=False)
    assert isinstance(MissingDependencyError("x"), ImportError)


# ---------------------------------------------------------------- playback sampling


@pytest.mark.parametrize("speed, fps", [(1.0, 30.0), (0.5, 24.0), (2.0, 30.0), (1.0, 7.0)])
def test_each_frame_shows_the_nearest_recorded_sample(speed, fps):
    t = np.cumsum(np.r_[0.0, np.full(1000, 1e-3)]) + 0.25  # s, from 0.25 to 1.25
    idx, tau = V.playback_indices(t, fps, speed)
    assert tau[0] == 0.0
    np.testing.assert_allclose(tau[-1], (t[-1] - t[0]) / speed, atol=1e-12)
    assert np.all(np.diff(tau) <= 1.0 / fps + 1e-12) and np.all(np.diff(tau) > 0)
    target = t[0] + speed * tau
    brute = np.argmin(np.abs(t[None, :] - target[:, None]), axis=1)
    np.testing.assert_allclose(t[idx], t[brute], atol=1e-15)
    assert idx[-1] == t.size - 1


def test_single_sample_result_gives_one_frame():
    idx, tau = V.playback_indices(np.array([0.0]), 30.0, 1.0)
    assert idx.tolist() == [0] and tau.tolist() == [0.0]


# ------------------------------------------------------------ scene vs. yourdfpy


def test_animated_arm_matches_yourdfpy_forward_kinematics(puma, puma_urdf):
    result = fake_result(puma.nq, T=301, t_final=1.5)
    viewer = V.Viewer(live=False).animate(result, puma, fps=20.0, speed=1.0)
    clips = _animations(viewer.recorded_commands())
    idx, tau = V.playback_indices(result.t, 20.0, 1.0)
    assert viewer.duration == pytest.approx(1.5)
    checked = 0
    for k in (0, len(idx) // 3, len(idx) - 1):
        puma_urdf.update_cfg(result.q[idx[k]])
        for link in puma_urdf.link_map.values():
            for i, visual in enumerate(link.visuals):
                origin = visual.origin if visual.origin is not None else np.eye(4)
                T = puma_urdf.get_transform(link.name) @ origin
                clip = clips[f"/meshcat/robot/arm/visuals/{link.name}_{i}"]
                pos, quat = _track(clip, "position")[k], _track(clip, "quaternion")[k]
                assert pos["time"] == k and clip["fps"] == 20.0
                np.testing.assert_allclose(pos["value"], T[:3, 3], atol=1e-9)
                assert np.linalg.norm(quat["value"]) == pytest.approx(1.0, abs=1e-12)
                R = _rotation_of_quat_xyzw(*quat["value"])
                np.testing.assert_allclose(R, T[:3, :3], atol=1e-9)
                checked += 1
    assert checked == 3 * 9


def test_ghost_follows_the_desired_motion(puma, puma_urdf):
    result = fake_result(puma.nq, T=201, t_final=1.0)
    viewer = V.Viewer(live=False).animate(result, puma, fps=10.0)
    clips = _animations(viewer.recorded_commands())
    idx, _ = V.playback_indices(result.t, 10.0, 1.0)
    k = len(idx) // 2
    puma_urdf.update_cfg(result.q_d[idx[k]])
    forearm = puma_urdf.link_map["link3"].visuals[0]
    T = puma_urdf.get_transform("link3") @ forearm.origin
    pos = _track(clips["/meshcat/robot/ghost/visuals/link3_0"], "position")[k]["value"]
    np.testing.assert_allclose(pos, T[:3, 3], atol=1e-9)
    arm = _track(clips["/meshcat/robot/arm/visuals/link3_0"], "position")[k]["value"]
    assert np.linalg.norm(np.subtract(arm, pos)) > 1e-3  # q differs from q_d here


def test_end_effector_traces_match_yourdfpy(puma, puma_urdf):
    result = fake_result(puma.nq, T=150)
    viewer = V.Viewer(live=False).animate(result, puma)
    objects = {c["path"]: c for c in viewer.recorded_commands() if c["type"] == "set_object"}
    for name, q in (("trace_actual", result.q), ("trace_desired", result.q_d)):
        obj = objects[f"/meshcat/robot/{name}"]["object"]
        assert obj["object"]["type"] == "Line"
        (geometry,) = obj["geometries"]
        packed = geometry["data"]["attributes"]["position"]
        points = np.frombuffer(packed["array"].data, dtype=np.float32).reshape(-1, 3)
        expected = []
        for qk in q:
            puma_urdf.update_cfg(qk)
            expected.append(puma_urdf.get_transform(puma.end_effector_frame)[:3, 3])
        np.testing.assert_allclose(points, np.array(expected), atol=2e-6)  # float32


def _materials(commands, prefix):
    out = []
    for c in commands:
        if c["type"] == "set_object" and c["path"].startswith(prefix):
            out.extend(c["object"].get("materials", []))
    return out


@pytest.mark.parametrize("robot_name", ["puma", "ur5"])
def test_ghost_is_translucent_and_the_arm_opaque(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    result = fake_result(robot.model.nq, T=61, t_final=0.5)
    commands = V.Viewer(live=False).animate(result, robot, fps=10.0).recorded_commands()
    n_visuals = len(robot.visual_model.geometryObjects)
    ghost = _materials(commands, "/meshcat/robot/ghost/")
    assert len(ghost) == n_visuals  # the DAE meshes of the ur5 too
    for m in ghost:
        assert m["transparent"] is True and m["opacity"] == pytest.approx(V.GHOST_RGBA[3])
    for m in _materials(commands, "/meshcat/robot/arm/"):
        assert m.get("opacity", 1.0) == 1.0


def test_comparison_places_results_side_by_side(puma):
    ctc, flc = fake_result(puma.nq, seed=1, label="CTC"), fake_result(puma.nq, seed=2, label="FLC")
    viewer = V.Viewer(live=False).animate([ctc, flc], puma, spacing=1.5, traces=False)
    commands = viewer.recorded_commands()
    offsets = {}
    for c in commands:
        if c["type"] == "set_transform" and c["path"] in ("/meshcat/CTC", "/meshcat/FLC"):
            offsets[c["path"]] = np.asarray(c["matrix"]).reshape(4, 4).T[:3, 3]
    np.testing.assert_allclose(offsets["/meshcat/FLC"] - offsets["/meshcat/CTC"], [0, 1.5, 0])
    clips = _animations(commands)
    assert {p.split("/")[2] for p in clips} == {"CTC", "FLC"}
    assert not any("trace" in c["path"] for c in commands)
    assert len(clips) == 2 * 2 * len(puma.visual_model.geometryObjects)  # arm + ghost each


def test_playback_speed_stretches_the_timeline(puma):
    result = fake_result(puma.nq, T=201, t_final=2.0)
    slow = V.Viewer(live=False).animate(result, puma, speed=0.5, fps=10.0, ghost=False)
    fast = V.Viewer(live=False).animate(result, puma, speed=4.0, fps=10.0, ghost=False)
    assert slow.duration == pytest.approx(4.0) and fast.duration == pytest.approx(0.5)
    n_slow = len(_track(next(iter(_animations(slow.recorded_commands()).values())), "position"))
    assert n_slow == 41


def test_show_draws_the_arm_at_q(puma, puma_urdf):
    q = np.array([0.3, -0.7, 1.1])
    commands = V.Viewer(live=False).show(puma, q).recorded_commands()
    path = "/meshcat/robot/arm/visuals/link3_0"
    (tf,) = [c for c in commands if c["type"] == "set_transform" and c["path"] == path]
    puma_urdf.update_cfg(q)
    T = puma_urdf.get_transform("link3") @ puma_urdf.link_map["link3"].visuals[0].origin
    np.testing.assert_allclose(np.asarray(tf["matrix"]).reshape(4, 4).T, T, atol=1e-9)


def test_standalone_html_needs_no_server_and_no_network(puma, tmp_path):
    result = fake_result(puma.nq, T=101)
    before = V._server
    out = V.export_html(result, tmp_path / "arm.html", puma)
    text = out.read_text()
    from meshcat.servers.zmqserver import VIEWER_ROOT

    bundle = Path(VIEWER_ROOT, "main.min.js").read_text()
    assert bundle in text  # the viewer code itself is inlined
    rest = text.replace(bundle, "")
    assert "new MeshCat.Viewer" in rest and "puma_fuzzy_scene" in rest
    for remote in ("src=", "href=", "http", "ws://", "connect("):
        assert remote not in rest
    assert V._server is before  # no server was started for the export
    n_commands = len(V.Viewer(live=False).animate(result, puma).recorded_commands())
    start = text.index("var puma_fuzzy_scene = [")
    scene = text[start : text.index("];", start)]
    assert scene.count('"') == 2 * n_commands


def test_viewer_works_with_any_robot_ur5(ur5, tmp_path):
    result = fake_result(ur5.model.nq, T=51, t_final=0.5)
    viewer = V.Viewer(live=False).animate(result, ur5, fps=10.0)
    assert len(_animations(viewer.recorded_commands())) == 2 * len(ur5.visual_model.geometryObjects)
    assert viewer.save_html(tmp_path / "ur5.html").stat().st_size > 1e6  # meshes embedded


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"speed": 0.0}, r"speed must be a finite number > 0; got 0.0"),
        ({"fps": float("nan")}, r"fps must be a finite number > 0"),
        ({"spacing": -1.0}, r"spacing must be a finite number > 0"),
        ({"repetitions": 0}, r"repetitions must be an integer >= 1"),
        ({"labels": ["a", "b"]}, r"one name per result: 1 results, 2 labels"),
        ({"labels": ["a/b"]}, r"label must be a non-empty name without '/'"),
    ],
)
def test_bad_animation_options_are_rejected(puma, kwargs, match):
    with pytest.raises(ConfigurationError, match=match):
        V.Viewer(live=False).animate(fake_result(puma.nq, T=11), puma, **kwargs)


def test_duplicate_labels_are_rejected(puma):
    r = fake_result(puma.nq, T=11)
    with pytest.raises(ConfigurationError, match=r"label 'x' is used twice"):
        V.Viewer(live=False).animate([r, r], puma, labels=["x", "x"])


def test_results_that_do_not_fit_the_robot_are_rejected(puma, ur5):
    with pytest.raises(InputError, match=r"robot\.q must have shape \(len\(t\), nq\) = \(11, 6\)"):
        V.Viewer(live=False).animate(fake_result(puma.nq, T=11), ur5)
    bad = fake_result(puma.nq, T=11)
    bad.q[4, 1] = np.nan
    with pytest.raises(InputError, match=r"robot\.q must be finite; got .*nan.* at index \(4, 1\)"):
        V.Viewer(live=False).animate(bad, puma)
    with pytest.raises(InputError, match=r"expected a SimulationResult .* without 'q_d'"):
        V.Viewer(live=False).animate(types.SimpleNamespace(t=[0.0], q=[[0, 0, 0]]), puma)
    back = fake_result(puma.nq, T=11)
    back.t[5] = back.t[4]
    with pytest.raises(InputError, match=r"t must be strictly increasing"):
        V.Viewer(live=False).animate(back, puma)
    with pytest.raises(InputError, match=r"q must have shape \(3,\)"):
        V.Viewer(live=False).show(puma, [0.0, 0.0])


def test_bad_export_paths_and_live_only_calls(puma, tmp_path):
    viewer = V.Viewer(live=False).show(puma)
    with pytest.raises(ConfigurationError, match=r"must end in \.html"):
        viewer.save_html(tmp_path / "arm.png")
    with pytest.raises(ConfigurationError, match=r"does not exist; create it"):
        viewer.save_html(tmp_path / "missing" / "arm.html")
    for call in (viewer.wait_for_browser, viewer.capture_image, viewer.jupyter_cell):
        with pytest.raises(ViewerError, match=r"live viewer"):
            call()
    assert viewer.url is None and viewer.n_browsers() == 0
    with pytest.raises(InputError, match=r"position must have shape \(3,\)"):
        viewer.set_camera([1.0, 2.0])
    with pytest.raises(ConfigurationError, match=r"timeout must be a finite number > 0"):
        V.Viewer(live=False, timeout=0)


# ----------------------------------------------------------------------- live server


@pytest.fixture(scope="module")
def server():
    srv = MeshcatServer()
    yield srv
    srv.stop()


def _listening(port: int) -> dict[str, str]:
    """Sockets in LISTEN on ``port``: inode -> local address (hex, as in /proc/net/tcp)."""
    found = {}
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        with open(table) as f:
            next(f)
            for line in f:
                fields = line.split()
                addr, hexport = fields[1].split(":")
                if fields[3] == "0A" and int(hexport, 16) == port:
                    found[fields[9]] = addr
    return found


def _socket_inodes(pid: int) -> set[str]:
    """Inodes of the sockets process ``pid`` holds open."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return inodes


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="reads Linux /proc/net/tcp")
def test_server_listens_on_loopback_only(server):
    assert server.web_url.startswith("http://127.0.0.1:")
    assert server.zmq_url.startswith("tcp://127.0.0.1:")
    owned = _socket_inodes(server.pid)
    for port in (server.web_port, server.zmq_port):
        ours = {inode: addr for inode, addr in _listening(port).items() if inode in owned}
        assert list(ours.values()) == ["0100007F"]  # 127.0.0.1, and nothing else


def test_calls_needing_a_browser_fail_instead_of_blocking(server, puma):
    viewer = V.Viewer(server=server, timeout=5.0)
    viewer.show(puma)
    with pytest.raises(ViewerError, match=r"no browser connected .* within 0\.3 s; open http"):
        viewer.wait_for_browser(timeout=0.3)
    with pytest.raises(ViewerError, match=r"no browser is connected"):
        viewer.capture_image(timeout=0.3)
    assert viewer.n_browsers() == 0  # the server still answers
    html = viewer.static_html()  # from the server, which holds the scene
    n_objects = len(puma.visual_model.geometryObjects)
    assert "MeshCat.Viewer" in html and 'id="pf-legend"' in html  # the toolkit's page
    n_commands = len(re.findall(r'^"[A-Za-z0-9+/=]+",?$', html, flags=re.M))
    assert n_commands > n_objects
    viewer.close()


@pytest.mark.slow  # a meshcat server started and stopped: about 1.5 s
def test_a_stopped_server_gives_a_viewer_error(puma):
    srv = MeshcatServer()
    viewer = V.Viewer(server=srv, timeout=2.0)
    port = srv.web_port
    srv.stop()
    srv.stop()  # idempotent
    assert not srv.running and not _port_open(port)
    assert not srv.log_path.exists()
    with pytest.raises(ViewerError, match=r"has stopped; start a new viewer"):
        viewer.show(puma)


def test_shared_server_is_reused_and_stopped(puma):
    first = V.start_server()
    try:
        assert V.start_server() is first and V.Viewer().url == first.web_url
    finally:
        V.stop_server()
    assert not first.running
    V.stop_server()  # idempotent


_CHILD = textwrap.dedent(
    """
    import json, sys, time
    from puma_fuzzy.viz import viewer
    srv = viewer.start_server()
    viewer.Viewer().show(__import__("puma_fuzzy").load_puma())
    print(json.dumps({"pid": srv.pid, "ports": [srv.web_port, srv.zmq_port],
                      "log": str(srv.log_path)}), flush=True)
    sys.stdin.readline()  # the test has looked at the server's sockets
    if sys.argv[1] == "wait":
        time.sleep(120)
    """
)


def _gone(pid: int) -> bool:
    """True when no process ``pid`` runs (a zombie, holding no socket, counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True
    except OSError:  # not Linux: fall back to signal 0
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        return False


@pytest.mark.slow
@pytest.mark.parametrize("ending", ["normal exit", "SIGTERM", "SIGKILL"])
def test_no_server_process_or_port_survives_its_python(ending):
    """Whatever way the Python that started it ends, the server and its sockets go.

    Sockets are identified by inode (Linux), so a port reused meanwhile by another
    program on this machine does not count; elsewhere the ports must refuse connections.
    """
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD, "exit" if ending == "normal exit" else "wait"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    info = json.loads(proc.stdout.readline())
    linux = os.path.exists(f"/proc/{info['pid']}/fd")
    if linux:
        owned = _socket_inodes(info["pid"])
        inodes = {i for port in info["ports"] for i in _listening(port) if i in owned}
        assert len(inodes) == 2  # web + zmq
    proc.stdin.write("go\n")
    proc.stdin.flush()
    if ending == "SIGTERM":
        proc.send_signal(signal.SIGTERM)
    elif ending == "SIGKILL":
        proc.kill()
    proc.wait(timeout=30)

    def still_listening() -> set:
        if not linux:
            return set()
        return {i for port in info["ports"] for i in _listening(port)} & inodes

    # A thread-group leader shows as zombie while its other threads still close the
    # process's files: wait for both, within a generous deadline.
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline and not (_gone(info["pid"]) and not still_listening()):
        time.sleep(0.05)
    assert _gone(info["pid"]), f"meshcat server {info['pid']} outlived its parent ({ending})"
    if linux:
        assert not still_listening(), f"the server's sockets still listen after {ending}"
    else:
        for port in info["ports"]:
            assert not _port_open(port), f"port {port} still open after {ending}"
    assert not Path(info["log"]).exists()


# ---------------------------------------------------------------------------- CLI


def test_cli_animate_writes_the_standalone_page(puma, tmp_path, capsys):
    from puma_fuzzy.cli import main

    result = puma_fuzzy.simulate(
        puma,
        puma_fuzzy.classical_ctc(puma),
        puma_fuzzy.PaperTrajectory(),
        t_final=0.5,
        dt=1e-3,
        progress=False,
    )
    saved = result.save(tmp_path / "run.npz")
    out = tmp_path / "run.html"
    assert main(["animate", str(saved), "--html", str(out), "--speed", "0.5"]) == 0
    assert str(out) in capsys.readouterr().out
    text = out.read_text()
    expected = V.Viewer(live=False).animate(result, puma, speed=0.5)
    assert expected.duration == pytest.approx(1.0)  # 0.5 s simulated at half speed
    blobs = text[text.index("var puma_fuzzy_scene = [") :].split("];")[0]
    assert blobs.count('"') == 2 * len(expected.recorded_commands())
    assert '"loop": true' in _scene_overlay(text)
    once = tmp_path / "once.html"
    assert main(["animate", str(saved), "--html", str(once), "--once"]) == 0
    assert '"loop": false' in _scene_overlay(once.read_text())
    assert main(["animate", str(saved), "--html", str(tmp_path / "run.png")]) == 2
    assert "must end in .html" in capsys.readouterr().err


# ------------------------------------------------------------------- page overlay, floor


def _scene_overlay(html: str) -> str:
    """The overlay JSON inside an exported page (decoded from its meshcat commands)."""
    import base64

    import umsgpack

    from puma_fuzzy.viz._page import OVERLAY_PROPERTY

    blobs = html[html.index("var puma_fuzzy_scene = [") :].split("];")[0]
    for b64 in blobs.split('"')[1::2]:
        cmd = umsgpack.unpackb(base64.b64decode(b64))
        if cmd.get("type") == "set_property" and cmd.get("property") == OVERLAY_PROPERTY:
            return cmd["value"]
    raise AssertionError("no overlay in the page")


def _overlay(commands) -> dict:
    from puma_fuzzy.viz._page import OVERLAY_PROPERTY

    sent = [
        c for c in commands if c["type"] == "set_property" and c["property"] == OVERLAY_PROPERTY
    ]
    assert sent and sent[-1]["path"] == "/meshcat"
    return json.loads(sent[-1]["value"])


def test_overlay_names_the_arms_and_the_time_settings(puma):
    a = fake_result(puma.nq, seed=1, label="CTC")
    b = fake_result(puma.nq, seed=2, label="Fuzzy CTC")
    a.meta["scenario"] = b.meta["scenario"] = "paper"
    viewer = V.Viewer(live=False).animate([a, b], puma, speed=0.5)
    info = _overlay(viewer.recorded_commands())
    assert info["title"] == "puma600: CTC vs Fuzzy CTC, scenario 'paper'"
    assert [g["name"] for g in info["groups"]] == ["CTC", "Fuzzy CTC"]
    assert info["t0"] == 0.0 and info["t_end"] == 2.0 and info["speed"] == 0.5
    labels = [item["label"] for item in info["legend"]]
    assert labels[0].startswith("arms:") and labels[1].startswith("ghost:")
    html = viewer.static_html()
    assert "<title>puma600: CTC vs Fuzzy CTC, scenario &#x27;paper&#x27;</title>" in html
    assert 'id="pf-legend"' in html and 'id="pf-time"' in html
    for control in ("pf-play", "pf-scrub", "pf-speed", "pf-loop"):  # the page's own player
        assert f'id="{control}"' in html
    assert info["loop"] is True and info["autoplay"] is True  # plays by itself, over and over
    assert "Open Controls" not in info["subtitle"] and "Space bar" in info["hint"]
    once = _overlay(
        V.Viewer(live=False).animate(a, puma, loop=False, play=False).recorded_commands()
    )
    assert once["loop"] is False and once["autoplay"] is False
    single = V.Viewer(live=False).animate(a, puma, ghost=False, traces=False, title="mine")
    info = _overlay(single.recorded_commands())
    assert info["title"] == "mine" and [g["name"] for g in info["groups"]] == ["CTC"]
    assert len(info["legend"]) == 2  # arm and floor: no ghost, no traces


def test_ghost_and_traces_do_not_share_the_links_colours(puma):
    links = {tuple(np.round(g.meshColor[:3], 2)) for g in puma.visual_model.geometryObjects}
    for rgb in (V.GHOST_RGBA[:3], V.TRACE_ACTUAL_RGB, V.TRACE_DESIRED_RGB):
        for link in links:
            assert np.abs(np.asarray(rgb) - np.asarray(link)).max() > 0.25, (rgb, link)


def test_floor_grid_lies_under_the_base_and_meshcat_grid_is_hidden(puma):
    viewer = V.Viewer(live=False).animate(fake_result(puma.nq), puma)
    cmds = viewer.recorded_commands()
    hidden = [c for c in cmds if c["path"] == "/Grid" and c["type"] == "set_property"]
    assert hidden and hidden[-1]["property"] == "visible" and hidden[-1]["value"] is False
    (floor,) = [c for c in cmds if c["type"] == "set_object" and c["path"] == "/meshcat/_floor"]
    geometry = floor["object"]["geometries"][0]
    xyz = np.frombuffer(geometry["data"]["attributes"]["position"]["array"].data, np.float32)
    z = xyz.reshape(-1, 3)[:, 2]
    np.testing.assert_allclose(z, 0.0, atol=1e-6)  # the Puma's floor plate bottom is z = 0
    # The ghost's base (fixed to the world) is hidden: it would tint the real one.
    ghost_base = [
        c
        for c in cmds
        if c["type"] == "set_property"
        and c["path"].startswith("/meshcat/robot/ghost/visuals/base_link")
    ]
    assert ghost_base and all(c["value"] is False for c in ghost_base)


def test_camera_frames_the_scene_in_meshcat_coordinates(puma):
    viewer = V.Viewer(live=False).animate(fake_result(puma.nq), puma)
    cmds = viewer.recorded_commands()
    info = _overlay(cmds)
    target, position = np.array(info["camera"]["target"]), np.array(info["camera"]["position"])
    assert 0.2 < target[2] < 1.0  # the middle of the arm, above the floor
    assert position[2] > target[2] and np.linalg.norm(position - target) > 1.0
    (cam,) = [c for c in cmds if c["path"] == "/Cameras/default/rotated/<object>"]
    # three.js is y-up: world (x, y, z) is sent as (x, z, -y)
    np.testing.assert_allclose(cam["value"], [position[0], position[2], -position[1]])
