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
- ``.pf-tag``: one name per arm, kept above that arm on screen (side-by-side views).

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
.pf-tag {
  position: absolute; transform: translate(-50%, -100%); padding: 2px 8px;
  border-radius: 4px; background: rgba(20, 20, 20, 0.78); color: #fff;
  font-size: 13px; font-weight: 600; white-space: nowrap; pointer-events: none;
}
"""

BODY = """<div id="meshcat-pane"></div>
<div id="pf-overlay" class="pf-empty"><div id="pf-title"></div><div id="pf-subtitle"></div>
<div id="pf-time"></div></div>
<ul id="pf-legend"></ul>
<div id="pf-tags"></div>"""

SCRIPT = """
(function () {
  "use strict";
  const PROPERTY = "%(property)s";
  const box = document.getElementById("pf-overlay");
  const title = document.getElementById("pf-title");
  const subtitle = document.getElementById("pf-subtitle");
  const legend = document.getElementById("pf-legend");
  const clock = document.getElementById("pf-time");
  const tagLayer = document.getElementById("pf-tags");
  let shown = null;
  let info = null;
  let tags = [];

  function node() {
    const tree = window.viewer && viewer.scene_tree;
    return tree && tree.children ? tree.children["meshcat"] : undefined;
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
    box.classList.toggle("pf-empty", !info.title);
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

  function tick() {
    try {
      const root = node();
      const raw = root && root.object ? root.object[PROPERTY] : undefined;
      if (raw !== undefined && raw !== shown) {
        shown = raw;
        rebuild(raw);
      }
      if (info) {
        const tau = sceneTime();
        if (tau === null || !info.animated) {
          clock.textContent = info.static_time || "";
        } else {
          const t = info.t0 + info.speed * tau;
          const state = viewer.animator.playing ? "playing" : "paused";
          clock.textContent = "t = " + t.toFixed(2) + " s of " + info.t_end.toFixed(2) +
            " s (" + state + ", " + info.speed_text + ")";
        }
        placeTags();
      }
    } catch (err) {
      console.error("puma_fuzzy overlay:", err);
    }
    requestAnimationFrame(tick);
  }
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
