"""The viewer's web page: meshcat's canvas plus a title, legend, time readout and arm names.

meshcat draws no text, so the page carries them as HTML elements over the canvas. The
Python side sends what to show as one JSON string in the ``puma_fuzzy_overlay`` property
of the ``/meshcat`` scene node (:data:`OVERLAY_PROPERTY`); the page's script reads it on
every animation frame, so it works the same in a standalone export (the scene is replayed
from the file) and in the live viewer (the server replays the scene to each browser).

Page elements (ids and classes tests can find):

- ``#pf-title`` and ``#pf-subtitle``: what is shown;
- ``#pf-legend`` (bottom left): one ``li`` per item (arm, ghost of q_d, traces, ...),
  each with a colour swatch;
- ``#pf-time``: simulation time ``t = t0 + speed * tau`` of the animation's scene time tau,
  updated while it plays and when the time scrubber moves;
- ``.pf-tag``: one name per arm, kept above that arm on screen (side-by-side views);
- ``#pf-controls`` (under the readout, shown for an animation): ``#pf-play`` (play / pause,
  "Replay" at the end), ``#pf-scrub`` (time scrubber in simulated seconds), ``#pf-speed``
  (playback speed, simulated seconds per second) and ``#pf-loop`` (play over and over, or
  stop at the last frame). The space bar toggles play.

The player drives meshcat's own animator (``viewer.animator``: ``play``, ``pause``,
``seek``, ``reset``, ``mixer.timeScale``), so meshcat's control panel stays in step with
the page. meshcat rewinds a finished clip to 0 and pauses it; the page sees that (the
mixer's ``finished`` event, then a paused timeline at 0) and either plays it again (loop)
or shows the last frame with a Replay button. ``window.puma_fuzzy_player`` exposes the
state (``state``: playing, paused, ended or none; ``loops``), ``toggle()`` and ``seek(t)``
(simulated s) for scripts and tests.

The overlay JSON also holds the camera (meshcat world coordinates, z up): the page puts
the orbit target at the middle of the scene, which meshcat's Python API cannot do.

Internal; no meshcat import here (the server child uses it too).
"""

from __future__ import annotations

import html as _html

OVERLAY_PROPERTY = "puma_fuzzy_overlay"
"""Property of the ``/meshcat`` node that carries the overlay JSON."""

CSS = """
body { margin: 0; font-family: system-ui, -apple-system, "Segoe UI", sans-serif; }
#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
#pf-overlay, #pf-legend {
  position: absolute; left: 8px; max-width: min(60vw, 560px);
  padding: 6px 10px; border-radius: 6px; background: rgba(255, 255, 255, 0.82);
  color: #111; font-size: 12px; line-height: 1.3; pointer-events: none;
  box-shadow: 0 1px 4px rgba(0, 0, 0, 0.25);
}
#pf-overlay { top: 8px; }
#pf-legend { bottom: 8px; list-style: none; margin: 0; }
#pf-overlay.pf-empty, #pf-legend:empty { display: none; }
#pf-title { font-weight: 600; font-size: 15px; }
#pf-subtitle { color: #444; font-size: 12px; margin-top: 2px; }
#pf-legend li { margin: 2px 0; display: flex; align-items: center; }
.pf-swatch {
  display: inline-block; width: 22px; height: 12px; margin-right: 7px;
  border: 1px solid rgba(0, 0, 0, 0.35); border-radius: 2px; flex: none;
}
.pf-swatch.pf-line { height: 0; border: none; border-top: 3px solid; border-radius: 0; }
#pf-time {
  margin-top: 4px; font-variant-numeric: tabular-nums; font-size: 14px; font-weight: 600;
}
#pf-controls {
  display: flex; align-items: center; gap: 8px; margin-top: 5px; pointer-events: auto;
}
#pf-controls[hidden] { display: none; }
#pf-controls button, #pf-controls select { font: inherit; font-size: 12px; }
#pf-play { min-width: 84px; padding: 2px 8px; font-weight: 600; cursor: pointer; }
#pf-scrub { flex: 1 1 180px; min-width: 120px; margin: 0; cursor: pointer; }
#pf-controls label { white-space: nowrap; }
#pf-hint { color: #555; font-size: 11px; margin-top: 3px; }
#pf-hint:empty { display: none; }
.pf-tag {
  position: absolute; transform: translate(-50%, -100%); padding: 2px 8px;
  border-radius: 4px; background: rgba(20, 20, 20, 0.78); color: #fff;
  font-size: 13px; font-weight: 600; white-space: nowrap; pointer-events: none;
}
"""

BODY = """<div id="meshcat-pane"></div>
<div id="pf-overlay" class="pf-empty"><div id="pf-title"></div><div id="pf-subtitle"></div>
<div id="pf-time"></div>
<div id="pf-controls" hidden>
<button id="pf-play" type="button" title="play or pause (space bar)">Play</button>
<input id="pf-scrub" type="range" min="0" max="1" step="any" value="0"
 title="simulated time: drag to move the arm" aria-label="simulated time (s)">
<label title="playback speed: simulated seconds per second">speed
<select id="pf-speed"></select></label>
<label title="play over and over, or stop at the last frame"><input id="pf-loop"
 type="checkbox" checked> loop</label>
</div>
<div id="pf-hint"></div></div>
<ul id="pf-legend"></ul>
<div id="pf-tags"></div>"""

SCRIPT = """
(function () {
  "use strict";
  const PROPERTY = "%(property)s";
  const SPEEDS = [0.1, 0.25, 0.5, 1, 2, 4];
  const $ = id => document.getElementById(id);
  const box = $("pf-overlay"), title = $("pf-title"), subtitle = $("pf-subtitle");
  const legend = $("pf-legend"), clock = $("pf-time"), tagLayer = $("pf-tags");
  const controls = $("pf-controls"), playButton = $("pf-play"), scrub = $("pf-scrub");
  const speedChoice = $("pf-speed"), loopBox = $("pf-loop"), hint = $("pf-hint");
  let shown = null;
  let info = null;
  let tags = [];
  let hooked = null;        // the animation mixer whose "finished" events we listen to
  let finished = false;     // a clip reached its end since the last play or seek
  let ended = false;        // stopped at the last frame (loop off)
  let dragging = false;     // the scrubber is held: do not move it under the pointer
  const player = { state: "none", loops: 0, toggle: toggle, seek: seekSim };
  window.puma_fuzzy_player = player;

  function node() {
    const tree = window.viewer && viewer.scene_tree;
    return tree && tree.children ? tree.children["meshcat"] : undefined;
  }

  function animator() {
    const a = window.viewer && viewer.animator;
    return a && a.actions && a.actions.length > 0 && info && info.animated ? a : null;
  }

  function fmtSpeed(x) {
    return Number(x.toPrecision(3)) + "x";
  }

  function buildSpeeds() {
    speedChoice.textContent = "";
    const values = SPEEDS.slice();
    if (!values.some(v => Math.abs(v - info.speed) < 1e-9)) values.push(info.speed);
    values.sort((a, b) => a - b);
    for (const v of values) {
      const opt = document.createElement("option");
      opt.value = String(v);
      opt.textContent = fmtSpeed(v);
      if (Math.abs(v - info.speed) < 1e-9) opt.selected = true;
      speedChoice.appendChild(opt);
    }
  }

  function timeScale() {
    return info && info.speed ? Number(speedChoice.value) / info.speed : 1;
  }

  function rebuild(raw) {
    info = JSON.parse(raw);
    title.textContent = info.title || "";
    subtitle.textContent = info.subtitle || "";
    legend.textContent = "";
    for (const item of info.legend || []) {
      const li = document.createElement("li");
      const sw = document.createElement("span");
      sw.className = "pf-swatch" + (item.shape === "line" ? " pf-line" : "");
      if (item.shape === "line") sw.style.borderTopColor = item.css;
      else sw.style.background = item.css;
      li.appendChild(sw);
      li.appendChild(document.createTextNode(item.label));
      legend.appendChild(li);
    }
    tagLayer.textContent = "";
    tags = (info.groups || []).map(g => {
      const div = document.createElement("div");
      div.className = "pf-tag";
      div.textContent = g.name;
      div.style.display = "none";
      tagLayer.appendChild(div);
      return { group: g.path, div: div };
    });
    box.classList.toggle("pf-empty", !info.title && !info.animated);
    if (info.animated) {
      scrub.min = String(info.t0);
      scrub.max = String(info.t_end);
      buildSpeeds();
      loopBox.checked = info.loop !== false;
    }
    hint.textContent = info.hint || "";
    if (info.camera && viewer.camera && viewer.controls) {
      const p = info.camera.position, c = info.camera.target;
      // meshcat world (z up) -> three.js world (y up): (x, y, z) -> (x, z, -y)
      viewer.camera.position.set(p[0], p[2], -p[1]);
      viewer.controls.target.set(c[0], c[2], -c[1]);
      viewer.controls.update();
      viewer.set_dirty();
    }
  }

  function sceneTime() {
    const a = viewer.animator;
    if (!a || !a.actions || a.actions.length === 0) return null;
    return a.actions.reduce((m, x) => Math.max(m, x.time), 0);
  }

  function seekScene(tau) {
    const a = animator();
    if (!a) return;
    finished = false;
    ended = false;
    a.seek(Math.max(0, Math.min(a.duration, tau)));
  }

  function seekSim(t) {
    if (info && info.animated) seekScene((t - info.t0) / info.speed);
    if (info) update();
  }

  function toggle() {
    const a = animator();
    if (!a) return;
    if (a.playing) {
      a.pause();
    } else if (ended || sceneTime() >= a.duration - 1e-9) {
      finished = false;
      ended = false;
      a.reset();  // replay from the start
      a.play();
    } else {
      finished = false;
      a.play();
    }
    a.mixer.timeScale = timeScale();
    update();
  }

  function follow(a) {
    // A new animation (meshcat makes a new mixer for each): listen for its end, set its speed.
    if (a.mixer !== hooked) {
      hooked = a.mixer;
      finished = false;
      ended = false;
      a.mixer.addEventListener("finished", () => { finished = true; });
      // Start from t0 at the first frame the page draws: meshcat started the clip when the
      // scene arrived, and a short clip may have run out while a large page was loading.
      if (info.autoplay !== false) {
        a.reset();
        a.play();
      }
    }
    a.mixer.timeScale = timeScale();
    // meshcat rewinds a finished clip to 0 and pauses it: play it again, or show its end.
    if (!a.playing && finished && sceneTime() === 0) {
      finished = false;
      if (loopBox.checked) {
        a.play();
        player.loops += 1;
      } else {
        a.seek(a.duration);
        ended = true;
      }
    }
    if (a.playing) ended = false;
  }

  function placeTags() {
    const root = node();
    if (!root || !viewer.camera) return;
    const THREE = MeshCat.THREE;
    const rect = viewer.renderer.domElement.getBoundingClientRect();
    for (const tag of tags) {
      const g = root.children[tag.group];
      if (!g) { tag.div.style.display = "none"; continue; }
      const target = g.children["arm"] ? g.children["arm"].object : g.object;
      target.updateMatrixWorld(true);
      const b = new THREE.Box3().setFromObject(target);
      if (b.isEmpty()) { tag.div.style.display = "none"; continue; }
      const p = new THREE.Vector3((b.min.x + b.max.x) / 2, b.max.y, (b.min.z + b.max.z) / 2);
      p.project(viewer.camera);
      if (p.z > 1) { tag.div.style.display = "none"; continue; }
      tag.div.style.left = (rect.left + (p.x + 1) / 2 * rect.width) + "px";
      tag.div.style.top = (rect.top + (1 - p.y) / 2 * rect.height - 6) + "px";
      tag.div.style.display = "block";
    }
  }

  function update() {
    // The readout, the button and the scrubber from the animator's state (every frame,
    // and at once after a click or a key).
    const a = animator();
    controls.hidden = !a;
    if (!a) {
      clock.textContent = info.static_time || "";
      player.state = "none";
      return;
    }
    follow(a);
    const t = info.t0 + info.speed * sceneTime();
    const state = a.playing ? "playing" : ended ? "ended" : "paused";
    player.state = state;
    clock.textContent = "t = " + t.toFixed(2) + " s of " + info.t_end.toFixed(2) +
      " s (" + state + ", " + fmtSpeed(Number(speedChoice.value)) + " speed)";
    playButton.textContent = a.playing ? "\u275a\u275a Pause" :
      ended ? "\u21bb Replay" : "\u25b6 Play";
    if (!dragging) scrub.value = String(t);
  }

  function tick() {
    try {
      const root = node();
      const raw = root && root.object ? root.object[PROPERTY] : undefined;
      if (raw !== undefined && raw !== shown) {
        shown = raw;
        rebuild(raw);
      }
      if (info) {
        update();
        placeTags();
      }
    } catch (err) {
      console.error("puma_fuzzy overlay:", err);
    }
    requestAnimationFrame(tick);
  }

  playButton.addEventListener("click", toggle);
  scrub.addEventListener("pointerdown", () => { dragging = true; });
  window.addEventListener("pointerup", () => { dragging = false; });
  scrub.addEventListener("input", () => seekSim(Number(scrub.value)));
  speedChoice.addEventListener("change", () => {
    const a = animator();
    if (a) a.mixer.timeScale = timeScale();
    if (info) update();
  });
  document.addEventListener("keydown", event => {
    if (event.code !== "Space" && event.key !== " ") return;
    const el = event.target;
    const tag = el && el.tagName ? el.tagName.toUpperCase() : "";
    // keep the space bar's own meaning on buttons, lists, check boxes and text fields
    if (tag === "BUTTON" || tag === "SELECT" || tag === "TEXTAREA") return;
    if (tag === "INPUT" && el.type !== "range") return;
    if (!animator()) return;
    event.preventDefault();
    toggle();
  });
  requestAnimationFrame(tick);
})();
"""


def overlay_script() -> str:
    """Return the overlay's JavaScript (runs after meshcat's bundle made ``viewer``)."""
    return SCRIPT % {"property": OVERLAY_PROPERTY}


def live_page(title: str = "puma_fuzzy viewer") -> str:
    """Return the live viewer's page: meshcat's bundle from the server, the overlay, connect."""
    return f"""<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{_html.escape(title)}</title>
<style>{CSS}</style>
</head>
<body>
{BODY}
<script type="text/javascript" src="main.min.js"></script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
try {{
    viewer.connect();
}} catch (e) {{
    console.info("Not connected to MeshCat websocket server: ", e);
}}
</script>
<script>{overlay_script()}</script>
</body>
</html>
"""
