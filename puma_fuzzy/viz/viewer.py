"""The arm in meshcat: live viewer on 127.0.0.1, animated results, standalone HTML.

Scene layout (meshcat paths under ``/meshcat``), one group per shown result::

    <label>/arm            the simulated arm q(t), URDF visuals, opaque
    <label>/ghost          the desired arm q_d(t), translucent
    <label>/trace_actual   end-effector path of q(t)   (meshcat Line)
    <label>/trace_desired  end-effector path of q_d(t) (meshcat Line)

Several results are placed side by side along the world y axis. Arms move on
meshcat's own animation timeline, which the page's own controls drive (it starts
playing and loops; play / pause, a time scrubber, a speed choice, the space bar):
scene time tau (s) maps to simulation time ``t = t0 + speed * tau``.

Everything here runs without a server when ``live=False`` (the scene is recorded
in-process and written as one HTML file that works offline from ``file://``).
With ``live=True`` the toolkit starts its own meshcat server bound to 127.0.0.1
(see :mod:`puma_fuzzy.viz._meshcat_server`), stopped when Python exits.

meshcat and pinocchio's MeshcatVisualizer are imported lazily: importing
``puma_fuzzy`` does not need them.
"""

from __future__ import annotations

import html as _html
import math
import os
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._files import atomic_write_text
from .._progress import progress_bar
from .._validation import finite_array
from ..errors import ConfigurationError, InputError, ViewerError
from . import _page
from ._meshcat_server import HOST, MeshcatServer, make_live_window, require_meshcat

__all__ = [
    "GHOST_RGBA",
    "TRACE_ACTUAL_RGB",
    "TRACE_DESIRED_RGB",
    "MeshcatServer",
    "Viewer",
    "animate",
    "export_html",
    "show",
    "start_server",
    "stop_server",
]

GHOST_RGBA = (0.20, 0.85, 0.35, 0.30)
"""Colour and opacity of the desired ("ghost") arm: translucent green (no link of the
Puma or of example-robot-data's arms is green)."""
TRACE_ACTUAL_RGB = (0.85, 0.10, 0.75)
"""Colour of the actual end-effector path (magenta)."""
TRACE_DESIRED_RGB = (0.05, 0.55, 0.15)
"""Colour of the desired end-effector path (dark green, the ghost's hue)."""
FLOOR_RGB = (0.45, 0.45, 0.50)
"""Colour of the floor grid drawn under the robots' base."""

_MAX_TRACE_POINTS = 2000
_PROGRESS_FRAMES = 3000  # recordings of more frames (about 2 s or more) show a progress bar

# ----------------------------------------------------------------------------- server

_server_lock = threading.Lock()
_server: MeshcatServer | None = None


def start_server(timeout: float = 20.0) -> MeshcatServer:
    """Return the toolkit's meshcat server, starting it (127.0.0.1 only) if needed.

    One server per Python process, shared by every live :class:`Viewer`; it stops
    at interpreter exit, or when its parent dies (no orphan, no open port).

    Raises:
        MissingDependencyError: meshcat is not installed.
        ViewerError: the server did not start within ``timeout`` s.

    """
    global _server
    with _server_lock:
        if _server is None or not _server.running:
            _server = MeshcatServer(timeout=timeout)
        return _server


def stop_server() -> None:
    """Stop the toolkit's meshcat server if it runs (idempotent)."""
    global _server
    with _server_lock:
        if _server is not None:
            _server.stop()
            _server = None


# ----------------------------------------------------------------- offline recording


class _RecordingWindow:
    """A meshcat window that keeps the scene in-process, as the server would.

    Commands are stored in a meshcat ``SceneTree`` with the server's own rules, so
    :meth:`get_scene` gives the same standalone HTML as ``static_html()`` does on a
    server, without any process, socket or browser.
    """

    web_url = None
    zmq_url = None

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self.page_title = "puma_fuzzy"

    def send(self, command: Any) -> None:
        import umsgpack
        from meshcat.servers.tree import SceneTree, find_node

        data = command.lower()
        cmd = data["type"]
        path = [p for p in data["path"].split("/") if p]
        packed = umsgpack.packb(data)
        if cmd == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                if path[-1] in parent:
                    del parent[path[-1]]
            else:
                self.tree = SceneTree()
            return
        node = find_node(self.tree, path)
        if cmd == "set_transform":
            node.transform = packed
        elif cmd == "set_object":
            node.object = packed
            node.properties = []
        elif cmd == "set_property":
            node.properties.append(packed)
        elif cmd == "set_animation":
            node.animation = packed
        else:  # pragma: no cover (meshcat has no other scene commands)
            raise ViewerError(f"cannot record meshcat command {cmd!r}")

    def get_scene(self) -> str:
        from meshcat.servers.tree import walk

        blobs: list[bytes] = []
        for node in walk(self.tree):
            for blob in (node.object, *node.properties, node.transform, node.animation):
                if blob is not None:
                    blobs.append(blob)
        return _standalone_html(blobs, self.page_title)

    def commands(self) -> list[dict]:
        """Return the scene as decoded meshcat commands, in the order a browser replays them."""
        import umsgpack
        from meshcat.servers.tree import walk

        out = []
        for node in walk(self.tree):
            for blob in (node.object, *node.properties, node.transform, node.animation):
                if blob is not None:
                    out.append(umsgpack.unpackb(blob))
        return out

    def close(self) -> None:
        pass


def _standalone_html(blobs: list[bytes], title: str = "puma_fuzzy") -> str:
    """One HTML file holding meshcat's viewer bundle and the scene commands (offline)."""
    import base64

    from meshcat.servers.zmqserver import VIEWER_ROOT

    bundle = Path(VIEWER_ROOT, "main.min.js").read_text(encoding="utf-8")
    scene = ",\n".join(f'"{base64.b64encode(b).decode("ascii")}"' for b in blobs)
    return f"""<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{_html.escape(title)}</title>
<style>{_page.CSS}</style>
</head>
<body>
{_page.BODY}
<script>
{bundle}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var puma_fuzzy_scene = [
{scene}
];
for (const b64 of puma_fuzzy_scene) {{
    const raw = atob(b64);
    const bytes = new Uint8Array(raw.length);
    for (let i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);
    viewer.handle_command_bytearray(bytes);
}}
</script>
<script>{_page.overlay_script()}</script>
</body>
</html>
"""


# --------------------------------------------------------------------------- helpers


def _rgb_int(rgb: Sequence[float]) -> int:
    r, g, b = (min(255, max(0, int(round(255 * c)))) for c in rgb[:3])
    return (r << 16) + (g << 8) + b


def _positive(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{name} must be a number > 0; got {value!r}") from exc
    if not (math.isfinite(x) and x > 0):
        raise ConfigurationError(f"{name} must be a finite number > 0; got {value!r}")
    return x


def _end_effector_frame_id(model: Any, robot: Any) -> int:
    name = getattr(robot, "end_effector_frame", None)
    if name is None:
        return model.nframes - 1
    if not model.existFrame(name):
        raise ConfigurationError(
            f"end-effector frame {name!r} is not a frame of model {model.name!r}; "
            f"choose one of {[f.name for f in model.frames][-5:]} (last five shown)"
        )
    return model.getFrameId(name)


def _frame_positions(model: Any, frame_id: int, Q: np.ndarray) -> np.ndarray:
    """World positions (m) of one frame for each row of Q (T, nq) -> (T, 3), by Pinocchio."""
    import pinocchio as pin

    data = model.createData()
    out = np.empty((Q.shape[0], 3))
    for k, q in enumerate(Q):
        pin.forwardKinematics(model, data, q)
        out[k] = pin.updateFramePlacement(model, data, frame_id).translation
    return out


def _validate_result(result: Any, nq: int, label: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    for attr in ("t", "q", "q_d"):
        if not hasattr(result, attr):
            raise InputError(
                f"{label}: expected a SimulationResult with attributes t, q, q_d; "
                f"got {type(result).__name__} without {attr!r}"
            )
    t = finite_array(f"{label}.t", result.t)
    q = finite_array(f"{label}.q", result.q)
    q_d = finite_array(f"{label}.q_d", result.q_d)
    if t.ndim != 1 or t.size < 1:
        raise InputError(f"{label}.t must be a 1-D array of times (s); got shape {t.shape}")
    for name, arr in (("q", q), ("q_d", q_d)):
        if arr.shape != (t.size, nq):
            raise InputError(
                f"{label}.{name} must have shape (len(t), nq) = ({t.size}, {nq}) for this "
                f"robot; got {arr.shape}. Animate a result with the robot that produced it"
            )
    if t.size > 1 and not (np.diff(t) > 0).all():
        raise InputError(f"{label}.t must be strictly increasing (s)")
    return t, q, q_d


MAX_FRAMES = 20_000
"""Most animation frames one :meth:`Viewer.animate` / :func:`export_html` call records,
summed over the results shown (each frame of a Puma costs about 15 kB of memory while
recording, about 2.3 kB of HTML and about 0.7 ms; 20 000 frames are 11 min at 30 fps)."""


def _check_frame_budget(times: list[np.ndarray], fps: float, speed: float) -> None:
    """Raise ConfigurationError before recording if the frames would exceed MAX_FRAMES."""
    frames = sum((float(t[-1] - t[0]) / speed) * fps + 2.0 for t in times)
    if not frames <= MAX_FRAMES:
        span = max(float(t[-1] - t[0]) for t in times)
        raise ConfigurationError(
            f"the animation would record about {frames:.3g} frames ({len(times)} result(s) of "
            f"up to {span:.3g} s at fps={fps:g}, speed={speed:g}; about 15 kB each); the limit "
            f"is MAX_FRAMES={MAX_FRAMES}: lower fps, raise speed, or animate a shorter part "
            f"(result.head(k))"
        )


def playback_indices(t: np.ndarray, fps: float, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices shown at each animation frame, and the frame times.

    Frame k is shown at scene time tau_k = k / fps (s) and holds the recorded sample
    nearest to t0 + speed * tau_k; the last frame holds the last sample.

    Returns:
        (indices (K,), tau (K,)) with K = floor((t_end - t0) / speed * fps) + 1 (+1 when
        the last sample falls between frames).

    """
    t = np.asarray(t, dtype=float)
    duration = (t[-1] - t[0]) / speed  # s of scene time
    n_frames = int(math.floor(duration * fps + 1e-9)) + 1
    tau = np.arange(n_frames) / fps
    if tau[-1] < duration - 1e-12:
        tau = np.append(tau, duration)
    target = t[0] + speed * tau
    right = np.clip(np.searchsorted(t, target), 1, max(t.size - 1, 1))
    left = right - 1
    if t.size == 1:
        return np.zeros(tau.size, dtype=int), tau
    pick_right = np.abs(t[right] - target) < np.abs(target - t[left])
    return np.where(pick_right, right, left), tau


# ---------------------------------------------------------------------- page overlay


def _css_rgba(rgba: Sequence[float]) -> str:
    r, g, b = (min(255, max(0, int(round(255 * c)))) for c in rgba[:3])
    a = float(rgba[3]) if len(rgba) > 3 else 1.0
    return f"rgba({r}, {g}, {b}, {a:.2f})"


def _visual_geometries(robot: Any) -> list[Any]:
    for attr in ("visual_model", "collision_model"):
        model = getattr(robot, attr, None)
        if model is not None and len(model.geometryObjects) > 0:
            return list(model.geometryObjects)
    return []


def _base_points(robot: Any, q: np.ndarray) -> np.ndarray:
    """World corners (m) of the bounding boxes of the geometry fixed to the world (the base).

    Falls back to the world origin when the robot has no such geometry (or no boxes).
    """
    import pinocchio as pin

    corners = []
    for geom in _visual_geometries(robot):
        if geom.parentJoint != 0:
            continue
        try:
            geom.geometry.computeLocalAABB()
            box = geom.geometry.aabb_local
            lo, hi = np.asarray(box.min_), np.asarray(box.max_)
        except (AttributeError, RuntimeError):
            continue
        scale = np.asarray(getattr(geom, "meshScale", np.ones(3)), dtype=float)
        placement = geom.placement  # fixed to joint 0, the universe: a world placement
        for cx in (lo[0], hi[0]):
            for cy in (lo[1], hi[1]):
                for cz in (lo[2], hi[2]):
                    local = scale * np.array([cx, cy, cz])
                    corners.append(placement.act(local))
    if not corners:
        return np.zeros((1, 3))
    del pin, q  # the base does not move with q
    return np.asarray(corners, dtype=float)


def _display_name(result: Any, label: str, single: bool) -> str:
    meta = getattr(result, "meta", None) or {}
    if single and label == "robot" and isinstance(meta.get("controller"), str):
        return str(meta["controller"])
    return label


def _default_title(robot: Any, results: list, names: list[str]) -> str:
    robot_name = getattr(robot, "name", None) or getattr(robot.model, "name", "robot")
    scenarios = {
        str((getattr(r, "meta", None) or {}).get("scenario"))
        for r in results
        if (getattr(r, "meta", None) or {}).get("scenario")
    }
    shown = " vs ".join(names) if len(names) > 1 else names[0]
    if shown == "robot":
        shown = "simulated motion"
    where = f", scenario '{next(iter(scenarios))}'" if len(scenarios) == 1 else ""
    return f"{robot_name}: {shown}{where}"


def _legend(robot: Any, ghost: bool, traces: bool, n_arms: int) -> list[dict[str, str]]:
    colours = []
    for geom in _visual_geometries(robot):
        css = _css_rgba([float(c) for c in geom.meshColor])
        if css not in colours:
            colours.append(css)
    stops = ", ".join(colours[:5]) if len(colours) > 1 else (colours or ["#888"])[0]
    arm_css = f"linear-gradient(90deg, {stops})" if len(colours) > 1 else stops
    what = "arms" if n_arms > 1 else "arm"
    items = [
        {
            "label": f"{what}: the simulated motion q(t), in the URDF's colours",
            "css": arm_css,
            "shape": "box",
        }
    ]
    if ghost:
        items.append(
            {
                "label": "ghost: the desired motion q_d(t)",
                "css": _css_rgba(GHOST_RGBA),
                "shape": "box",
            }
        )
    if traces:
        items.append(
            {
                "label": "path of the end effector, actual q(t)",
                "css": _css_rgba(TRACE_ACTUAL_RGB),
                "shape": "line",
            }
        )
        items.append(
            {
                "label": "path of the end effector, desired q_d(t)",
                "css": _css_rgba(TRACE_DESIRED_RGB),
                "shape": "line",
            }
        )
    items.append(
        {
            "label": "floor grid: 0.25 m squares under the base",
            "css": _css_rgba(FLOOR_RGB),
            "shape": "line",
        }
    )
    return items


# ------------------------------------------------------------------------------ arms


class _Arm:
    """One robot drawn by pinocchio's MeshcatVisualizer under ``<root>``."""

    def __init__(self, vis: Any, robot: Any, root: str, rgba: Sequence[float] | None):
        import pinocchio as pin
        from pinocchio.visualize import MeshcatVisualizer

        self.model = robot.model
        visual_model = getattr(robot, "visual_model", None)
        if visual_model is None or len(visual_model.geometryObjects) == 0:
            visual_model = getattr(robot, "collision_model", None)
        if visual_model is None or len(visual_model.geometryObjects) == 0:
            raise ConfigurationError(
                f"robot {getattr(robot, 'name', self.model.name)!r} has no visual or "
                f"collision geometry to draw; give its URDF <visual> elements"
            )
        if rgba is not None:
            visual_model = visual_model.copy()
            for geom in visual_model.geometryObjects:
                geom.meshColor = np.asarray(rgba, dtype=float)
                geom.overrideMaterial = True  # also recolours DAE meshes
        self.visual_model = visual_model
        self.root = root
        self.viz = MeshcatVisualizer(self.model, None, visual_model)
        self.viz.initViewer(viewer=vis)
        self.viz.loadViewerModel(rootNodeName=root)
        self._pin = pin
        if rgba is not None:
            self._recolour_collada(vis, rgba)

    def _recolour_collada(self, vis: Any, rgba: Sequence[float]) -> None:
        """Give Collada meshes the colour too: their own materials ignore the override.

        pinocchio sends a .dae as a ``_meshfile_object`` whose materials come from the
        file; as a ``_meshfile_geometry`` with a separate material it takes ours.
        """
        import meshcat.geometry as mg

        vt = self._pin.GeometryType.VISUAL
        for geom in self.visual_model.geometryObjects:
            if Path(geom.meshPath).suffix.lower() != ".dae":
                continue
            material = mg.MeshPhongMaterial(
                color=_rgb_int(rgba), opacity=float(rgba[3]), transparent=float(rgba[3]) < 1.0
            )
            node = vis[self.viz.getViewerNodeName(geom, vt)]
            node.set_object(mg.DaeMeshGeometry.from_file(geom.meshPath), material)

    def node_paths(self) -> list[str]:
        """Meshcat paths (relative to /meshcat) of the visual geometries."""
        vt = self._pin.GeometryType.VISUAL
        return [self.viz.getViewerNodeName(g, vt) for g in self.visual_model.geometryObjects]

    def display(self, q: np.ndarray) -> None:
        self.viz.display(q)

    def placements(self, q: np.ndarray) -> list[np.ndarray]:
        """4x4 world transforms of each visual geometry at q, without mesh scale.

        Animation tracks carry position and orientation only; the mesh scale set by
        the first :meth:`display` stays on the node.
        """
        pin = self._pin
        viz = self.viz
        pin.forwardKinematics(self.model, viz.data, q)
        pin.updateGeometryPlacements(self.model, viz.data, self.visual_model, viz.visual_data)
        n = len(self.visual_model.geometryObjects)
        return [viz.visual_data.oMg[i].homogeneous for i in range(n)]


# ----------------------------------------------------------------------------- viewer


class Viewer:
    """A meshcat scene showing robots and animated simulation results.

    Args:
        live: True to draw into the toolkit's meshcat server (started on 127.0.0.1
            if needed; open :attr:`url` in a browser); False to record the scene
            in-process only (for :meth:`save_html` / notebooks; no server, no port).
        server: a running :class:`MeshcatServer` to use instead of the shared one.
        timeout: seconds any request to the server may take before ViewerError.

    Raises:
        MissingDependencyError: meshcat is not installed (says what to install).
        ViewerError: the server cannot be started or reached.

    """

    def __init__(
        self, *, live: bool = True, server: MeshcatServer | None = None, timeout: float = 10.0
    ):
        meshcat = require_meshcat()
        self.timeout = _positive("timeout", timeout)
        self.live = bool(live)
        if self.live:
            self.server: MeshcatServer | None = server if server is not None else start_server()
            window = make_live_window(self.server, self.timeout)
        else:
            self.server = None
            window = _RecordingWindow()
        self._window = window
        self.vis = meshcat.Visualizer(window=window)
        self._groups: list[str] = []
        self._base_z: float | None = None  # m: floor height of the robots drawn
        self._animated = False
        self.duration: float = 0.0  # s of scene time of the current animation

    # -- access --------------------------------------------------------------------

    @property
    def url(self) -> str | None:
        """Web address of the live viewer (http://127.0.0.1:PORT/static/), None offline."""
        return self.server.web_url if self.server is not None else None

    def wait_for_browser(self, timeout: float = 10.0) -> None:
        """Block until a browser shows the live viewer, at most ``timeout`` s.

        Raises:
            ViewerError: offline viewer, or no browser connected in time.

        """
        self._need_live("wait_for_browser")
        self._window.wait(_positive("timeout", timeout))

    def n_browsers(self) -> int:
        """Return the number of browsers connected to the live viewer (0 offline)."""
        return self._window.n_clients() if self.live else 0

    def capture_image(self, timeout: float = 10.0) -> np.ndarray:
        """RGBA image (H, W, 4) uint8 of the scene as a connected browser renders it.

        Raises:
            ViewerError: offline, no browser connected, or no image within ``timeout`` s.

        """
        self._need_live("capture_image")
        return np.asarray(self._window.get_image(_positive("timeout", timeout)))

    def _need_live(self, what: str) -> None:
        if not self.live:
            raise ViewerError(
                f"{what} needs a live viewer with a browser; this one records offline "
                f"(live=False). Use Viewer(live=True) and open its url"
            )

    # -- scene ---------------------------------------------------------------------

    def clear(self) -> None:
        """Remove every robot, ghost and trace this viewer drew."""
        for group in self._groups:
            self.vis[group].delete()
        self._groups = []
        self._base_z = None
        if self._animated:
            import meshcat.animation

            self.vis.set_animation(meshcat.animation.Animation(), play=False)  # empty timeline
            self._animated = False
        self.duration = 0.0

    def _new_group(self, label: str, offset: Sequence[float]) -> None:
        if not label or "/" in label:
            raise ConfigurationError(f"label must be a non-empty name without '/'; got {label!r}")
        if label in self._groups:
            raise ConfigurationError(f"label {label!r} is used twice; give distinct labels")
        self._groups.append(label)
        T = np.eye(4)
        T[:3, 3] = offset
        self.vis[label].set_transform(T)

    def show(self, robot: Any, q: Any = None, *, label: str = "robot") -> Viewer:
        """Draw ``robot`` at configuration ``q`` (rad; default: the neutral one)."""
        import pinocchio as pin

        self.clear()
        model = robot.model
        q = pin.neutral(model) if q is None else self._q(model, q, "q")
        self._new_group(label, (0.0, 0.0, 0.0))
        arm = _Arm(self.vis, robot, f"{label}/arm", None)
        arm.display(q)
        ee = _frame_positions(model, _end_effector_frame_id(model, robot), q[None])
        base = _base_points(robot, q)
        self._base_z = float(base[:, 2].min())
        points = np.vstack([ee, base])
        self._floor(points)
        camera = self._frame_camera(points)
        name = getattr(robot, "name", None) or model.name
        self._overlay(
            {
                "title": f"{name} at q = [{', '.join(f'{x:.3g}' for x in q)}] rad",
                "subtitle": "A still pose (no animation).",
                "legend": _legend(robot, False, False, 1),
                "groups": [],
                "animated": False,
                "static_time": "",
                "camera": camera,
            }
        )
        return self

    @staticmethod
    def _q(model: Any, q: Any, name: str) -> np.ndarray:
        arr = finite_array(name, q)
        if arr.shape != (model.nq,):
            raise InputError(
                f"{name} must have shape ({model.nq},) for this robot; got {arr.shape}"
            )
        return arr

    def animate(
        self,
        results: Any,
        robot: Any = None,
        *,
        labels: Sequence[str] | None = None,
        speed: float = 1.0,
        fps: float = 30.0,
        ghost: bool = True,
        traces: bool = True,
        spacing: float | None = None,
        play: bool = True,
        repetitions: int = 1,
        title: str | None = None,
        loop: bool = True,
    ) -> Viewer:
        """Animate one result, or several side by side, on meshcat's timeline.

        The page shows, as HTML over the 3-D view, a title, a legend (arm, ghost of q_d,
        traces), the simulation time while it plays, the name of each arm, and a player:
        play / pause (also the space bar), a time scrubber, a speed choice and a loop switch.
        It starts playing when the page opens (``play``) and plays over and over
        (``loop``), or stops at the last frame with a Replay button (``loop=False``).

        Args:
            results: a ``SimulationResult`` (t (T,) s, q and q_d (T, nq) rad) or a
                sequence of them (e.g. CTC and FLC), placed along the world y axis.
            robot: the robot that produced the results (default: the Puma 600).
            labels: one name per result (scene-tree group); default "robot" for one
                result, else each result's ``meta["label"]`` or ``meta["controller"]``
                (``result_i`` when missing or not distinct).
            speed: playback speed, simulated seconds per scene second (1 = recorded rate).
            fps: animation frames per scene second; each frame shows the nearest sample.
            ghost: draw the desired arm q_d(t) as a translucent ghost.
            traces: draw the end-effector paths of q(t) and q_d(t).
            spacing: distance (m) between arms side by side (default: from their reach).
            play: start playing as soon as the page (or a browser of the live viewer) opens.
            repetitions: times meshcat plays the clip before it counts as finished.
            title: the page's title (default: robot, controllers and scenario).
            loop: play again from the start at the end (the page's loop switch starts on);
                False stops at the last frame with a Replay button.

        Raises:
            InputError: a result does not fit the robot (shapes, NaN, times).
            ConfigurationError: bad speed, fps, labels or spacing.

        """
        import meshcat.animation

        if robot is None:
            from ..model.puma import load_puma  # lazily: the viewer works with any Robot

            robot = load_puma()
        single = not isinstance(results, (list, tuple))
        results = [results] if single else list(results)
        if not results:
            raise ConfigurationError("results is empty; give at least one SimulationResult")
        speed = _positive("speed", speed)
        fps = _positive("fps", fps)
        if int(repetitions) != repetitions or repetitions < 1:
            raise ConfigurationError(f"repetitions must be an integer >= 1; got {repetitions!r}")
        labels = self._labels(results, labels, single)
        model = robot.model
        ee = _end_effector_frame_id(model, robot)
        checked = [
            _validate_result(r, model.nq, lab) for r, lab in zip(results, labels, strict=True)
        ]
        _check_frame_budget([t for t, _, _ in checked], fps, speed)

        # End-effector paths (m) from Pinocchio forward kinematics, decimated for drawing.
        paths = []
        for t, q, q_d in checked:
            step = max(1, int(math.ceil(t.size / _MAX_TRACE_POINTS)))
            idx = np.unique(np.append(np.arange(0, t.size, step), t.size - 1))
            paths.append(
                (_frame_positions(model, ee, q[idx]), _frame_positions(model, ee, q_d[idx]))
            )
        if spacing is None:
            reach = max(float(np.max(np.linalg.norm(np.vstack(p)[:, :2], axis=1))) for p in paths)
            spacing = max(0.8, 2.0 * reach + 0.4)
        else:
            spacing = _positive("spacing", spacing)
        offsets = [
            np.array([0.0, (i - (len(results) - 1) / 2.0) * spacing, 0.0])
            for i in range(len(results))
        ]

        self.clear()
        anim = meshcat.animation.Animation(default_framerate=fps)
        duration = 0.0
        n_frames = sum(playback_indices(t, fps, speed)[0].size for t, _, _ in checked)
        n_frames *= 2 if ghost else 1
        bar = progress_bar(
            None if n_frames > _PROGRESS_FRAMES else False,
            total=n_frames,
            desc="recording animation",
            unit="frame",
        )
        for (t, q, q_d), label, offset, (p_act, p_des) in zip(
            checked, labels, offsets, paths, strict=True
        ):
            self._new_group(label, [float(x) for x in offset])
            idx, tau = playback_indices(t, fps, speed)
            duration = max(duration, float(tau[-1]))
            shown = [(_Arm(self.vis, robot, f"{label}/arm", None), q)]
            if ghost:
                shown.append((_Arm(self.vis, robot, f"{label}/ghost", GHOST_RGBA), q_d))
            for arm, qs in shown:
                arm.display(qs[0])
                paths_ = arm.node_paths()
                for k, i in enumerate(idx):
                    frame = anim.at_frame(self.vis, k)
                    for node, T in zip(paths_, arm.placements(qs[i]), strict=True):
                        frame[node].set_transform(T)
                if bar is not None:
                    bar.update(idx.size)
            if ghost:  # the base does not move: a ghost of it would only tint the real one
                ghost_arm = shown[1][0]
                for node, geom in zip(
                    ghost_arm.node_paths(), ghost_arm.visual_model.geometryObjects, strict=True
                ):
                    if geom.parentJoint == 0:
                        self.vis[node].set_property("visible", False)
            if traces:
                self._line(f"{label}/trace_actual", p_act, TRACE_ACTUAL_RGB)
                self._line(f"{label}/trace_desired", p_des, TRACE_DESIRED_RGB)
        if bar is not None:
            bar.close()
        self.vis.set_animation(anim, play=play, repetitions=int(repetitions))
        self._animated = True
        self.duration = duration
        shown_points = [np.vstack(p) + o for p, o in zip(paths, offsets, strict=True)]
        base = [
            _base_points(robot, q[0]) + o for (_, q, _), o in zip(checked, offsets, strict=True)
        ]
        points = np.vstack(shown_points + base)
        self._base_z = float(np.vstack(base)[:, 2].min())
        self._floor(points)
        camera = self._frame_camera(points)
        t0 = min(float(t[0]) for t, _, _ in checked)
        t_end = max(float(t[-1]) for t, _, _ in checked)
        names = [_display_name(r, lab, single) for r, lab in zip(results, labels, strict=True)]
        self._overlay(
            {
                "title": title if title is not None else _default_title(robot, results, names),
                "subtitle": (
                    f"{len(results)} arms side by side, named above each." if not single else ""
                ),
                "hint": "Space bar: play / pause. Drag the view to turn it, scroll to zoom.",
                "loop": bool(loop),
                "autoplay": bool(play),
                "legend": _legend(robot, ghost, traces, len(results)),
                "groups": [{"path": lab, "name": n} for lab, n in zip(labels, names, strict=True)],
                "animated": True,
                "t0": t0,
                "t_end": t_end,
                "speed": speed,
                "speed_text": f"{speed:g}x speed",
                "camera": camera,
            }
        )
        return self

    def _overlay(self, data: dict) -> None:
        """Send the page's title, legend, time settings and camera (see ``_page``)."""
        import json

        self.vis.set_property(_page.OVERLAY_PROPERTY, json.dumps(data))
        if isinstance(self._window, _RecordingWindow):
            self._window.page_title = str(data.get("title") or "puma_fuzzy")

    def _floor(self, points: np.ndarray) -> None:
        """Hide meshcat's 20 m grid; draw one under the base, a little wider than the scene.

        The floor sits at the lowest point of the robots' fixed (base) geometry. A grid that
        ends before the camera also renders in headless (SwiftShader) browsers, which drop
        lines passing behind the camera.
        """
        import meshcat.geometry as g

        self.vis["/Grid"].set_property("visible", False)
        z = float(points[:, 2].min()) if self._base_z is None else self._base_z
        lo, hi = points[:, :2].min(axis=0) - 0.5, points[:, :2].max(axis=0) + 0.5
        step = 0.25  # m between grid lines
        xs = np.arange(math.floor(lo[0] / step), math.ceil(hi[0] / step) + 1) * step
        ys = np.arange(math.floor(lo[1] / step), math.ceil(hi[1] / step) + 1) * step
        segs = [((x, ys[0], z), (x, ys[-1], z)) for x in xs]
        segs += [((xs[0], y, z), (xs[-1], y, z)) for y in ys]
        pts = np.asarray(segs, dtype=np.float32).reshape(-1, 3).T
        self.vis["_floor"].set_object(
            g.LineSegments(
                g.PointsGeometry(np.ascontiguousarray(pts)),
                g.LineBasicMaterial(color=_rgb_int(FLOOR_RGB)),
            )
        )

    @staticmethod
    def _labels(results: list, labels: Sequence[str] | None, single: bool) -> list[str]:
        if labels is None:
            if single:
                return ["robot"]
            names: list[str] = []
            for i, r in enumerate(results):
                meta = getattr(r, "meta", None) or {}
                name = meta.get("label") or meta.get("controller")
                ok = isinstance(name, str) and name and "/" not in name
                names.append(str(name) if ok else f"result_{i}")
            if len(set(names)) != len(names):
                names = [f"result_{i}" for i in range(len(results))]
            return names
        labels = [str(x) for x in labels]
        if len(labels) != len(results):
            raise ConfigurationError(
                f"labels must give one name per result: {len(results)} results, "
                f"{len(labels)} labels ({labels})"
            )
        return labels

    def _line(self, path: str, points: np.ndarray, rgb: Sequence[float]) -> None:
        import meshcat.geometry as g

        geometry = g.PointsGeometry(np.ascontiguousarray(points.T, dtype=np.float32))
        self.vis[path].set_object(g.Line(geometry, g.LineBasicMaterial(color=_rgb_int(rgb))))

    def _frame_camera(self, points: np.ndarray) -> dict[str, list[float]]:
        """Frame ``points`` (world, m): camera on the +x side, above; returns it for the page.

        The page (see ``_page``) aims the orbit target at the middle of the scene; meshcat's
        own page keeps looking at the origin, so the position set here frames both.
        """
        lo, hi = points.min(axis=0), points.max(axis=0)
        centre = 0.5 * (lo + hi)
        radius = max(0.3, 0.5 * float(np.linalg.norm(hi - lo)))  # m
        direction = np.array([1.0, 0.55, 0.45])
        direction /= np.linalg.norm(direction)
        # 75 deg vertical field of view: the bounding sphere fits at about radius / tan(30 deg)
        position = centre + 1.6 * radius * direction
        self.set_camera(position)
        return {"position": position.tolist(), "target": centre.tolist()}

    def set_camera(self, position: Any) -> None:
        """Put the camera at ``position`` (world x, y, z in m, z up); it looks at the origin.

        pin 4.1.0's setCameraPosition is broken with meshcat 0.3.2; this sets the
        ``position`` property of meshcat's camera object, which lives in three.js
        coordinates (y up): world (x, y, z) is sent as (x, z, -y).
        """
        p = finite_array("position", position)
        if p.shape != (3,):
            raise InputError(f"position must have shape (3,) (x, y, z in m); got {p.shape}")
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(p[0]), float(p[2]), -float(p[1])]
        )

    # -- output --------------------------------------------------------------------

    def recorded_commands(self) -> list[dict]:
        """Return the offline scene as decoded meshcat commands (dicts: type, path, ...).

        Raises:
            ViewerError: on a live viewer (the server holds its scene).

        """
        if self.live:
            raise ViewerError(
                "recorded_commands needs an offline viewer (live=False); a live viewer's "
                "scene is on the server: use static_html()"
            )
        return self._window.commands()

    def static_html(self) -> str:
        """Return the whole scene (and its animation) as one standalone HTML page."""
        return self._window.get_scene()

    def save_html(self, path: str | os.PathLike) -> Path:
        """Write :meth:`static_html` to ``path``; it opens from file:// without a server."""
        out = Path(path)
        if out.suffix.lower() not in (".html", ".htm"):
            raise ConfigurationError(f"HTML export path must end in .html; got {str(path)!r}")
        if not out.parent.exists():
            raise ConfigurationError(
                f"directory {str(out.parent)!r} does not exist; create it or choose another path"
            )
        # atomic: a failed write (full disk) leaves an earlier file at ``path`` unchanged
        return atomic_write_text(out, self.static_html(), what="HTML file")

    def render_static(self, height: int = 480) -> Any:
        """Return an IPython HTML iframe embedding the scene itself (offline, no server)."""
        from IPython.display import HTML

        doc = _html.escape(self.static_html(), quote=True)
        return HTML(
            f'<div style="width: 100%; height: {int(height)}px"><iframe srcdoc="{doc}" '
            f'style="width: 100%; height: 100%; border: none"></iframe></div>'
        )

    def jupyter_cell(self, height: int = 480) -> Any:
        """Return an IPython HTML iframe onto the live viewer (this machine only)."""
        from IPython.display import HTML

        self._need_live("jupyter_cell")
        return HTML(
            f'<div style="width: 100%; height: {int(height)}px"><iframe src="{self.url}" '
            f'style="width: 100%; height: 100%; border: none"></iframe></div>'
        )

    def close(self) -> None:
        """Release this viewer's connection (the shared server keeps running)."""
        self._window.close()

    def __repr__(self) -> str:
        where = self.url if self.live else "offline"
        return f"Viewer({where}, groups={self._groups}, duration={self.duration:.3g} s)"


# ------------------------------------------------------------------- module functions


def show(robot: Any, q: Any = None, *, live: bool = True, viewer: Viewer | None = None) -> Viewer:
    """Draw ``robot`` at ``q`` (rad; default neutral) and return the :class:`Viewer`.

    With ``live=True`` open ``viewer.url`` (http://127.0.0.1:PORT/static/) in a browser.
    """
    viewer = viewer if viewer is not None else Viewer(live=live)
    return viewer.show(robot, q)


def animate(
    results: Any,
    robot: Any = None,
    *,
    live: bool = True,
    viewer: Viewer | None = None,
    **options: Any,
) -> Viewer:
    """Animate a result (or several side by side) in meshcat; see :meth:`Viewer.animate`."""
    viewer = viewer if viewer is not None else Viewer(live=live)
    return viewer.animate(results, robot, **options)


def export_html(results: Any, path: str | os.PathLike, robot: Any = None, **options: Any) -> Path:
    """Write a standalone animated HTML file of ``results`` (no server; opens from file://).

    ``options`` are those of :meth:`Viewer.animate` (labels, speed, fps, ghost, traces, ...).
    At most :data:`MAX_FRAMES` frames (duration / speed x fps, summed over the results) are
    recorded; more raise ConfigurationError before anything is allocated. The file is
    written atomically.
    """
    viewer = Viewer(live=False)
    viewer.animate(results, robot, **options)
    return viewer.save_html(path)


_ = HOST  # re-exported for documentation: the only address the server uses
