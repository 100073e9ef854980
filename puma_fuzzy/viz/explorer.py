"""A live gain explorer for notebooks: sliders for the gains, the fuzzy scheduler and the plant.

:func:`explore` builds a :class:`GainExplorer`: ipywidgets sliders for the classical CTC's
Kp, Kv, the fuzzy scheduler's gain bounds, its input scale factors G1, G2 and the SN/SP peak,
a scenario choice and the plant mismatch (mass scale, payload). Every change re-runs the
classical CTC and the fuzzy CTC (about 10 ms each for 2 s with the compiled step) and redraws
one figure: the paper's Figure 3 panels (q_d and q, the error with the settling band), the
gains Kp(t), Kv(t), and a table of metrics. A button sends the two runs to the meshcat view.

The figure is a plain matplotlib ``Figure`` drawn by Agg into an ``ipywidgets.Image``, lines
updated in place (no new figure per change); ``explorer.figure`` shows it in a notebook as a
PNG too (for a static copy of the notebook, where widgets do not render). A change draws only
the lines over a saved background. The gain panels have fixed log ranges over the sliders'
bounds; the position and error panels keep their range while the data fit it and fill a
quarter of it, and a new range (1-2-5 ticks, with headroom) redraws that panel alone into its
own cell of the figure, or pastes it from an earlier rendering of the same range: the image
equals a full draw pixel for pixel (times: benchmarks/bench_explorer.py).

The runs are a pure function of the parameters, :meth:`GainExplorer.run`, so a test (or a
user) can check the figure against a direct :func:`~puma_fuzzy.simulate`.

Needs ipywidgets (``pip install '.[notebooks]'``); imported when an explorer is made.
"""

from __future__ import annotations

import html
import math
import struct
import time
import zlib
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import ConfigurationError, DivergenceError, MissingDependencyError

__all__ = ["PARAMETERS", "GainExplorer", "Parameter", "explore"]

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Parameter:
    """One slider: its range, default and what it means (with its unit)."""

    low: float
    high: float
    default: float
    label: str
    help: str
    log: bool = False
    step: float | None = None


PARAMETERS: dict[str, Parameter] = {
    "Kp": Parameter(50.0, 3000.0, 300.0, "CTC Kp (1/s²)", "classical CTC stiffness gain", True),
    "Kv": Parameter(5.0, 150.0, 35.0, "CTC Kv (1/s)", "classical CTC damping gain", True),
    "Kp_min": Parameter(50.0, 3000.0, 300.0, "fuzzy Kp min (1/s²)", "gain at zero error", True),
    "Kp_max": Parameter(50.0, 3000.0, 1200.0, "fuzzy Kp max (1/s²)", "gain at full error", True),
    "Kv_min": Parameter(5.0, 150.0, 35.0, "fuzzy Kv min (1/s)", "gain at zero error rate", True),
    "Kv_max": Parameter(5.0, 150.0, 70.0, "fuzzy Kv max (1/s)", "gain at full error rate", True),
    "G1": Parameter(
        0.01, 1.0, 0.1, "G1 (1/deg)", "x_p = sat(G1 e): 1/G1 is the error of a full input", True
    ),
    "G2": Parameter(
        0.001,
        0.2,
        1.0 / 60.0,
        "G2 (s/deg)",
        "x_v = sat(G2 e'): 1/G2 is the rate of a full input",
        True,
    ),  # fmt: skip
    "peak": Parameter(
        0.1, 0.9, 0.5, "SN/SP peak", "where the small sets SN, SP peak on [-1, 1]", step=0.05
    ),
    "mass_scale": Parameter(
        0.5, 2.0, 1.0, "plant mass ×", "plant link masses and inertias / the model's", step=0.05
    ),
    "payload": Parameter(
        0.0, 5.0, 0.0, "payload (kg)", "unknown mass at the wrist of the plant", step=0.1
    ),
}
"""The explorer's parameters (SI units inside except G1, G2, which are per degree here)."""

_CONTROLLERS = ("CTC", "Fuzzy CTC")
_COLOURS = ("C0", "C1")
_MAX_POINTS = 600  # samples drawn per line (the metrics use every sample)
_YLABEL_PT = 40.0  # y labels this far left of their axes (room for tick labels like "−1500")
_XLABEL_PT = 16.0  # the x label this far below its axes
_CACHED_PANELS = 96  # rendered panels kept (about 0.2 MB each), the least recently used go


def _tick_text(value: float, _pos: Any = None) -> str:
    """Return a short tick label: 3 significant digits, "1.5e3" rather than "1.5e+03"."""
    if value == 0:
        return "0"
    text = f"{value:.0f}" if 1e3 <= abs(value) < 1e5 and float(value).is_integer() else ""
    text = text or f"{value:.3g}"
    if "e" in text:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}e{int(exponent)}"
    return text.replace("-", "\N{MINUS SIGN}")


def _png(rgba: np.ndarray) -> bytes:
    """Encode an RGBA image as PNG: rows unfiltered, zlib level 1 (a third of Pillow's time).

    Pillow tries a filter per row and needs RGB copied out of the RGBA buffer; the alpha
    channel (all opaque) costs little once compressed.
    """
    h, w = rgba.shape[:2]
    rows = np.empty((h, 1 + 4 * w), np.uint8)
    rows[:, 0] = 0  # filter type None
    rows[:, 1:] = rgba.reshape(h, 4 * w)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    header = struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)  # 8-bit RGBA
    return (
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(rows.data, 1))
        + chunk(b"IEND", b"")
    )  # fmt: skip


def _gain_range(name: str) -> tuple[float, float]:
    """Return the Kp or Kv panels' fixed y range: the sliders' bounds with a margin (log)."""
    p = PARAMETERS[name]
    return p.low / 1.25, p.high * 1.25


def _log_ticks(lo: float, hi: float) -> list[float]:
    """1, 2, 5 times powers of ten within [lo, hi]."""
    ticks = []
    for e in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1):
        ticks += [f * 10.0**e for f in (1, 2, 5) if lo <= f * 10.0**e <= hi]
    return ticks


def _nice_step(x: float) -> float:
    """Return the smallest of 1, 2, 5 times a power of ten that is >= x > 0."""
    e = math.floor(math.log10(x))
    for f in (1.0, 2.0, 5.0, 10.0):
        if f * 10.0**e >= x * (1 - 1e-9):
            return f * 10.0**e
    return 10.0 ** (e + 1)  # pragma: no cover


def _linear_limits(lo: float, hi: float, old: Any) -> tuple[int, int, float] | None:
    """Limits for data in [lo, hi]: ``(k_lo, k_hi, step)``, the range k_lo step .. k_hi step.

    None: keep ``old``, which holds the data with a margin of 2 % of their span and which they
    fill to at least a quarter. New limits are multiples of a 1-2-5 tick step with 15 % of
    headroom on each side, so that most changes keep them, and few distinct ranges (rendered
    once each, see ``GainExplorer._render``) come back.
    """
    span = max(hi - lo, 0.02 * max(abs(lo), abs(hi), 1.0))  # 0.02 deg: a fifth of the band
    if old is not None:
        o_lo, o_hi = old[0] * old[2], old[1] * old[2]
        margin = 0.02 * span
        if o_lo <= lo - margin and hi + margin <= o_hi and span >= 0.25 * (o_hi - o_lo):
            return None
    pad = 0.15 * span
    step = _nice_step((span + 2 * pad) / 3)  # 3 to 6 tick labels: a cheaper panel draw
    return math.floor((lo - pad) / step), math.ceil((hi + pad) / step), step


def _ipywidgets() -> Any:
    try:
        import ipywidgets
    except ImportError as exc:
        raise MissingDependencyError(
            "the gain explorer needs ipywidgets, which is not installed; run "
            "`pip install ipywidgets` (or `pip install '.[notebooks]'`)"
        ) from exc
    return ipywidgets


def _scenario(name_or_scenario: Any) -> Any:
    from ..sim.scenarios import Scenario, get_scenario

    if isinstance(name_or_scenario, Scenario):
        return name_or_scenario
    return get_scenario(str(name_or_scenario))


class GainExplorer:
    """Sliders, one figure and a metrics table; see :func:`explore`.

    Attributes:
        sliders: parameter name -> its ipywidgets slider (names of :data:`PARAMETERS`).
        scenario_choice: the scenario dropdown.
        image: the ipywidgets ``Image`` holding the rendered figure (PNG).
        metrics: the ipywidgets ``HTML`` table of metrics.
        figure: the matplotlib ``Figure`` (4 rows: q, error, Kp, Kv; one column per joint).
        results: the last runs, ``{"CTC": SimulationResult, "Fuzzy CTC": SimulationResult}``.
        stride: every ``stride``-th sample is drawn.
        last_redraw: seconds the last change took (runs, metrics, lines, PNG); ``timings``
            splits it (s) and says whether the whole figure was drawn (``full_draw``), how
            many axes changed range (``axes_redrawn``) and how many of those were drawn
            (``panels_drawn``; the others were pasted from earlier renderings).
        full_draws: how many redraws drew the whole figure (first draw, new time window).
        axes_redraws: how many axes changed range (redrawn alone or pasted in their cell).
        panels_drawn: how many of those were drawn (a range not rendered before).
        widget: the whole explorer as one ipywidgets box (what a notebook shows).

    """

    def __init__(
        self,
        robot: Any = None,
        *,
        scenario: Any = "paper",
        t_final: float = 2.0,
        dt: float = 1e-3,
        viewer: Any = None,
        **values: float,
    ):
        widgets = _ipywidgets()
        from ..sim.scenarios import SCENARIOS

        if robot is None:
            from ..model.puma import load_puma

            robot = load_puma()
        if robot.nv != 3:
            raise ConfigurationError(
                f"the explorer runs the paper's scenarios on a 3-joint arm; {robot.name!r} has "
                f"{robot.nv} joints. Use pf.simulate and result.plot() for other robots"
            )
        if not (math.isfinite(t_final) and t_final > 0 and math.isfinite(dt) and 0 < dt < t_final):
            raise ConfigurationError(
                f"t_final and dt must be times > 0 s with dt < t_final; got {t_final!r}, {dt!r}"
            )
        unknown = sorted(set(values) - set(PARAMETERS))
        if unknown:
            raise ConfigurationError(
                f"unknown explorer parameters {unknown}; choose from {list(PARAMETERS)}"
            )
        self.robot = robot
        self.t_final = float(t_final)
        self.dt = float(dt)
        self.viewer = viewer
        self._hold = False
        self.results: dict[str, Any] = {}
        self.last_redraw = math.nan
        self.error: str | None = None
        first = _scenario(scenario)
        choices = list(SCENARIOS)
        if first.name not in SCENARIOS:
            choices.append(first.name)
        self._scenarios = {**SCENARIOS, first.name: first}

        self.sliders: dict[str, Any] = {}
        for name, p in PARAMETERS.items():
            value = float(values.get(name, p.default))
            if name == "mass_scale" and name not in values:
                value = first.plant_mass_scale
            if name == "payload" and name not in values:
                value = first.plant_payload_mass
            if not (p.low <= value <= p.high):
                raise ConfigurationError(
                    f"{name} = {value!r} is outside the slider's range [{p.low}, {p.high}] "
                    f"({p.label})"
                )
            common = dict(
                value=value,
                description=p.label,
                tooltip=p.help,
                continuous_update=False,
                style={"description_width": "150px"},
                layout=widgets.Layout(width="360px"),
            )
            if p.log:
                slider = widgets.FloatLogSlider(
                    base=10, min=math.log10(p.low), max=math.log10(p.high), step=0.01,
                    readout_format=".3g", **common,
                )  # fmt: skip
            else:
                slider = widgets.FloatSlider(
                    min=p.low, max=p.high, step=p.step or (p.high - p.low) / 100,
                    readout_format=".2f", **common,
                )  # fmt: skip
            slider.observe(self._changed, names="value")
            self.sliders[name] = slider
        self.scenario_choice = widgets.Dropdown(
            options=choices,
            value=first.name,
            description="scenario",
            tooltip="the paper's scenarios (puma-fuzzy scenarios): plant, reference, disturbance",
            style={"description_width": "150px"},
            layout=widgets.Layout(width="360px"),
        )
        self.scenario_choice.observe(self._scenario_changed, names="value")
        self.reset_button = widgets.Button(
            description="paper's values", tooltip="back to the paper's gains and scheduler"
        )
        self.reset_button.on_click(lambda _: self.reset())
        self.viewer_button = widgets.Button(
            description="show in meshcat",
            icon="cube",
            tooltip="animate the two runs side by side in the meshcat viewer",
        )
        self.viewer_button.on_click(lambda _: self.send_to_viewer())
        self.viewer_link = widgets.HTML("")
        self.image = widgets.Image(format="png", layout=widgets.Layout(width="100%"))
        self.metrics = widgets.HTML("")
        self.status = widgets.HTML("")

        self._make_figure()
        self.redraw()

        s = self.sliders
        group = lambda title, names: widgets.VBox(  # noqa: E731
            [widgets.HTML(f"<b>{title}</b>")] + [s[n] for n in names]
        )
        controls = widgets.HBox(
            [
                group("classical CTC", ["Kp", "Kv"]),
                group("fuzzy scheduler", ["Kp_min", "Kp_max", "Kv_min", "Kv_max"]),
                group("fuzzy inputs", ["G1", "G2", "peak"]),
                widgets.VBox(
                    [
                        widgets.HTML("<b>scenario and plant</b>"),
                        self.scenario_choice,
                        s["mass_scale"],
                        s["payload"],
                        widgets.HBox([self.reset_button, self.viewer_button]),
                        self.viewer_link,
                    ]
                ),
            ],
            layout=widgets.Layout(flex_flow="row wrap"),
        )
        self.widget = widgets.VBox([controls, self.status, self.image, self.metrics])

    # -- the runs: a pure function of the parameters ------------------------------------------

    @property
    def params(self) -> dict[str, float]:
        """The current slider values by name (see :data:`PARAMETERS`)."""
        return {k: float(w.value) for k, w in self.sliders.items()}

    @property
    def scenario(self) -> Any:
        """The chosen :class:`~puma_fuzzy.sim.scenarios.Scenario`, cut to the explorer's window."""
        return self._window(self._scenarios[self.scenario_choice.value])

    def _window(self, sc: Any) -> Any:
        t_final = self.t_final
        onset = getattr(sc.disturbance, "t_start", None)
        if onset is not None and float(onset) + 1.0 > t_final:
            t_final = float(onset) + 2.0  # show the disturbance and what follows it
        transient = min(sc.transient, 0.5 * t_final)
        return replace(sc, t_final=t_final, dt=self.dt, transient=transient)

    def controllers(self, params: dict[str, float] | None = None) -> dict[str, Any]:
        """Build the classical CTC and the fuzzy CTC of ``params`` (default: the sliders)."""
        from ..control.controllers import classical_ctc, fuzzy_ctc
        from ..control.scheduler import paper_scheduler

        p = {**self.params, **(params or {})}
        sc = self.scenario
        common = {
            "friction_compensation": sc.friction_compensation,
            "torque_limit": sc.torque_limit,
        }
        scheduler = paper_scheduler(  # its systems are cached per SN/SP peak (10 ms each)
            self.robot.nv,
            G1=p["G1"] / DEG,  # 1/deg -> 1/rad
            G2=p["G2"] / DEG,  # s/deg -> s/rad
            Kp_min=min(p["Kp_min"], p["Kp_max"]),
            Kp_max=max(p["Kp_min"], p["Kp_max"]),
            Kv_min=min(p["Kv_min"], p["Kv_max"]),
            Kv_max=max(p["Kv_min"], p["Kv_max"]),
            peak=p["peak"],
        )
        return {
            "CTC": classical_ctc(self.robot, p["Kp"], p["Kv"], name="CTC", **common),
            "Fuzzy CTC": fuzzy_ctc(self.robot, scheduler, name="Fuzzy CTC", **common),
        }

    def plant(self, params: dict[str, float] | None = None) -> Any:
        """Return the true robot of ``params``: the model with the mass scale and the payload."""
        p = {**self.params, **(params or {})}
        sc = self.scenario
        if (p["mass_scale"], p["payload"], sc.plant_friction_scale) == (1.0, 0.0, 1.0):
            return self.robot
        return self.robot.perturbed(
            mass_scale=p["mass_scale"],
            payload_mass=p["payload"],
            friction_scale=sc.plant_friction_scale,
        )

    def run(self, params: dict[str, float] | None = None) -> dict[str, Any]:
        """Simulate both controllers with ``params`` (default: the sliders); label -> result.

        A run that diverges is kept up to its last good step (``meta["diverged_at"]``).
        """
        sc = self.scenario
        plant = self.plant(params)
        out = {}
        for label, controller in self.controllers(params).items():
            try:
                out[label] = sc.run(controller, plant)
            except DivergenceError as exc:
                res = exc.result
                res.meta["diverged_at"] = float(exc.time)
                out[label] = res
        return out

    # -- the view ------------------------------------------------------------------------------

    def _make_figure(self) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.colors import to_rgba
        from matplotlib.figure import Figure
        from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator, NullLocator
        from matplotlib.transforms import offset_copy

        n = self.robot.nv
        fig = Figure(figsize=(3.6 * n, 8.4), dpi=80)
        self._canvas = FigureCanvasAgg(fig)
        axes = fig.subplots(4, n, sharex=True, squeeze=False)
        fig.subplots_adjust(left=0.08, right=0.98, top=0.9, bottom=0.06, hspace=0.25, wspace=0.3)
        self.axes = axes
        label_at = lambda ax, x, y: offset_copy(ax.transAxes, fig, x, y, units="points")  # noqa: E731
        self.lines: dict[tuple[str, str, int], Any] = {}
        names = self.robot.joint_names
        for j in range(n):
            a_q, a_e, a_kp, a_kv = axes[:, j]
            self.lines[("q_d", "", j)] = a_q.plot([], [], color="k", lw=2.2, alpha=0.3)[0]
            self.lines[("q_d", "", j)].set_label("$q_d$")
            for label, colour in zip(_CONTROLLERS, _COLOURS, strict=True):
                for key, ax in (("q", a_q), ("e", a_e), ("Kp", a_kp), ("Kv", a_kv)):
                    (line,) = ax.plot([], [], color=colour, lw=1.2, label=label)
                    self.lines[(key, label, j)] = line
            a_q.set_title(f"Fig. 3({'abcdefgh'[j]}) segment {j + 1} ({names[j]})", fontsize=10)
            a_q.set_ylabel("position (deg)")
            a_e.set_ylabel("error $q_d - q$ (deg)")
            a_kp.set_ylabel("$K_p$ (1/s$^2$)")
            a_kv.set_ylabel("$K_v$ (1/s)")
            a_kv.set_xlabel("t (s)")
            a_e.axhline(0.0, color="0.6", lw=0.6)
            for ax in axes[:, j]:
                ax.grid(alpha=0.3)
                ax.tick_params(axis="y", labelsize=9)
                # Labels at fixed places (matplotlib would measure every tick label of the
                # 12 shared axes to place them at each draw of one axes).
                ax.yaxis.set_label_coords(0.0, 0.5, transform=label_at(ax, -_YLABEL_PT, 0.0))
                ax.xaxis.set_label_coords(0.5, 0.0, transform=label_at(ax, 0.0, -_XLABEL_PT))
            for ax in (a_q, a_e):  # ticks: set with the range (_fit_limits)
                ax.yaxis.set_major_formatter(FuncFormatter(_tick_text))
            # The gains stay within their sliders' bounds: fixed log ranges over those bounds,
            # so these panels never rescale, and Kp = 50 is as readable as Kp = 3000.
            for ax, name in ((a_kp, "Kp"), (a_kv, "Kv")):
                lo, hi = _gain_range(name)
                ax.set_yscale("log")
                ax.set_ylim(lo, hi)
                ax.yaxis.set_major_locator(FixedLocator(_log_ticks(lo, hi)))
                ax.yaxis.set_major_formatter(FuncFormatter(_tick_text))
                ax.yaxis.set_minor_locator(NullLocator())
            a_kv.xaxis.set_major_locator(MaxNLocator(5))
        self._band = [
            # over the grid (zorder 1.5): everything a range changes is drawn after the time
            # axis, which a rescaled panel keeps (see _render)
            axes[1, j].axhspan(-0.1, 0.1, color="gold", alpha=0.25, lw=0, zorder=1.6)
            for j in range(n)
        ]
        fig.suptitle(
            "Classical CTC vs fuzzy CTC: the paper's Figure 3 panels (rows 1-2) and the gains",
            fontsize=10,
            y=0.995,
        )
        # One legend above the panels, where no line passes: it stays in the background.
        fig.legend(
            [self.lines[("q_d", "", 0)], *(self.lines[("q", c, 0)] for c in _CONTROLLERS),
             self._band[0]],
            ["desired $q_d$", *_CONTROLLERS, "settling band ±0.1 deg (error panels)"],
            loc="upper center", bbox_to_anchor=(0.5, 0.975), ncol=4, fontsize=9, frameon=False,
        )  # fmt: skip
        # Lines change at every redraw; axes, ticks and labels only when a range does (drawing
        # those is most of the time): blit the lines onto a saved background. The values of
        # the parameters are HTML above the image (drawing text costs about 20 ms here).
        for artist in self.lines.values():
            artist.set_animated(True)
        self._background: Any = None  # the figure without the lines (RGBA array)
        self._cells: dict[Any, Any] = {}  # axes -> (rows, columns) of the figure it alone draws in
        self._panels: dict[Any, Any] = {}  # (row, column, ranges, band) -> the cell's pixels
        self._index = {ax: rc for rc, ax in np.ndenumerate(axes)}
        self._bases: dict[Any, Any] = {}  # axes -> its panel with patch and time axis only
        self._face = to_rgba(fig.get_facecolor())
        self._limits: dict[tuple[int, int], Any] = {}
        self._xlim: float | None = None
        self._band_deg: Any = None
        self.figure = fig
        self.full_draws = 0
        self.axes_redraws = 0
        self.panels_drawn = 0

    def _fit_limits(self) -> list[Any]:
        """Choose y ranges that hold every line; return the axes whose range changed.

        Position and error panels: see :func:`_linear_limits` (kept while the data fit and
        fill a quarter of the range). Gain panels: the sliders' bounds (log), widened only if
        a gain ever left them.
        """
        changed = []
        for (r, c), ax in np.ndenumerate(self.axes):
            ys = [ln.get_ydata() for ln in ax.lines if ln.get_animated() and len(ln.get_ydata())]
            finite = np.concatenate([np.asarray(y, float) for y in ys]) if ys else np.zeros(1)
            finite = finite[np.isfinite(finite)]
            lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (-1.0, 1.0)
            old = self._limits.get((r, c))
            new: Any
            if r >= 2:  # Kp, Kv: positive, within the sliders' bounds
                g_lo, g_hi = _gain_range("Kp" if r == 2 else "Kv")
                new = (min(g_lo, lo / 1.25) if lo > 0 else g_lo, max(g_hi, hi * 1.25))
                if new == old:
                    continue
                ax.set_ylim(*new)
            else:
                new = _linear_limits(lo, hi, old)
                if new is None:
                    continue
                k_lo, k_hi, step = new
                ax.set_ylim(k_lo * step, k_hi * step)
                ax.set_yticks(np.arange(k_lo, k_hi + 1) * step)
            self._limits[(r, c)] = new
            changed.append(ax)
        return changed

    def _find_cells(self, renderer: Any) -> dict[Any, Any]:
        """Split the figure under the legend into one cell per axes where they do not overlap.

        A cell holds its axes' frame, grid, ticks, tick labels, labels and title and nothing
        of another artist, so an axes whose range changed is redrawn into its cell alone.
        Boundaries (pixels): between rows, half-way across the gap (the top row ends under
        the legend); within a row, right of everything the left axes draws. An axes left
        without a cell (in this layout, the bottom row: its last time label reaches the next
        column's label) is redrawn with the whole figure, which the fixed gain ranges make
        never happen.
        """
        from matplotlib.transforms import Bbox

        fig = self.figure
        W, H = (int(round(v)) for v in fig.bbox.size)
        nr, nc = self.axes.shape

        def extent(ax: Any) -> Any:
            parts = [ax.bbox, ax.yaxis.label.get_window_extent(renderer)]
            parts += [t.get_window_extent(renderer) for t in ax.get_xticklabels() if t.get_text()]
            parts += [t.get_window_extent(renderer) for t in ax.get_yticklabels() if t.get_text()]
            if ax.xaxis.label.get_text():
                parts.append(ax.xaxis.label.get_window_extent(renderer))
            if ax.title.get_text():
                parts.append(ax.title.get_window_extent(renderer))
            return Bbox.union(parts)

        boxes = [[extent(self.axes[r, c]) for c in range(nc)] for r in range(nr)]
        legend = fig.legends[0].get_window_extent(renderer) if fig.legends else None
        ys = [H if legend is None else math.floor(legend.y0) - 1]  # display y, top row first
        for r in range(1, nr):
            ys.append(int(round(0.5 * (self.axes[r - 1, 0].bbox.y0 + self.axes[r, 0].bbox.y1))))
        ys.append(0)
        cells = {}
        for r in range(nr):
            top = max(b.y1 for b in boxes[r])
            bottom = min(b.y0 for b in boxes[r])
            if not (top + 1 < ys[r] and (r == nr - 1 or ys[r + 1] < bottom - 1)):
                continue
            xs = [0]
            for c in range(1, nc):
                x = math.floor(boxes[r][c - 1].x1) + 2
                xs.append(x if x < math.floor(boxes[r][c].x0) - 1 else -1)
            xs.append(W)
            if min(xs) < 0:
                continue
            for c in range(nc):
                ax = self.axes[r, c]
                rows = slice(H - ys[r], H - ys[r + 1])
                # Left of the axes and right of its y label: the tick labels. The rest of the
                # cell under the title: the panel. Label and title stay in the background.
                x_label = math.floor(ax.yaxis.label.get_window_extent(renderer).x1) + 2
                x_axes = math.floor(ax.bbox.x0) - 1
                top = ys[r]
                if ax.title.get_text():
                    top = min(top, math.floor(ax.title.get_window_extent(renderer).y0) - 1)
                if not (xs[c] <= x_label < x_axes and ax.bbox.y1 + 2 < top):
                    continue
                cells[ax] = (
                    (rows, slice(x_label, x_axes)),
                    (slice(H - top, H - ys[r + 1]), slice(x_axes, xs[c + 1])),
                )
        return cells

    def _draw_base(self, ax: Any, buffer: Any, face: Any, renderer: Any) -> Any:
        """Return the pixels of the panel part of ``ax``'s cell with its patch and time axis."""
        part = self._cells[ax][1]
        buffer[part] = face
        ax.patch.draw(renderer)
        ax.xaxis.draw(renderer)
        return buffer[part].copy()

    @staticmethod
    def _above_time_axis(ax: Any) -> list[Any]:
        """Return what ax.draw draws after its patch and time axis, in its order (no title)."""
        skip = {id(a) for a in (ax.patch, ax.xaxis, ax.title, ax._left_title, ax._right_title)}
        artists = [
            a for a in ax.get_children()
            if id(a) not in skip and a.get_visible() and not a.get_animated()
        ]  # fmt: skip
        if any(a.get_zorder() < ax.xaxis.get_zorder() for a in artists):
            raise AssertionError("an artist under the time axis")  # pragma: no cover
        return sorted(artists, key=lambda a: a.get_zorder())

    def _panel_fits(self, ax: Any, renderer: Any) -> bool:
        """Whether the tick labels ``ax`` just drew lie inside its cell (its left part)."""
        rows, cols = self._cells[ax][0]
        H = int(round(self.figure.bbox.height))
        for t in ax.get_yticklabels():
            if not t.get_visible() or not t.get_text():
                continue
            b = t.get_window_extent(renderer)
            if b.x0 < cols.start + 1 or b.y1 > H - rows.start - 1 or b.y0 < H - rows.stop + 1:
                return False
        return True

    def _render(self, full: bool, rescaled: Any = ()) -> bytes:
        """Draw and encode the PNG: the lines over the saved background.

        ``full``: draw the whole figure first (first draw, a new time window or band);
        ``rescaled``: axes whose range changed. Each axes owns a cell of the figure
        (:meth:`_find_cells`); a rescaled axes' cell is pasted from the panels rendered
        before for that range, else drawn alone (fill, ``ax.draw``) and kept. The result
        equals a full draw pixel for pixel (tests/test_explorer.py).
        """
        canvas = self._canvas
        renderer = canvas.get_renderer()

        def key(ax: Any) -> Any:  # what a cell's pixels depend on
            r, c = self._index[ax]
            band = None if self._band_deg is None else float(self._band_deg[c])
            return r, c, self._limits.get((r, c)), self._xlim, band

        if any(ax not in self._cells for ax in rescaled):
            full = True  # an axes without a cell of its own: draw everything
        if not (full or self._background is None) and rescaled:
            buffer = np.asarray(canvas.buffer_rgba())
            face = np.round(np.asarray(self._face) * 255).astype(np.uint8)
            for ax in rescaled:
                panel = self._panels.pop(key(ax), None)
                cell = self._cells[ax]
                if panel is None:
                    # The panel as ax.draw makes it: its background and time axis (the same
                    # for every range: drawn once per time window), then the artists above.
                    base = self._bases.get(ax)
                    if base is None:
                        base = self._bases[ax] = self._draw_base(ax, buffer, face, renderer)
                    buffer[cell[0]] = face
                    buffer[cell[1]] = base
                    ax.yaxis.label.set_visible(False)  # outside the cell: not drawn again
                    try:
                        for artist in self._above_time_axis(ax):
                            artist.draw(renderer)
                    finally:
                        ax.yaxis.label.set_visible(True)
                    if not self._panel_fits(ax, renderer):
                        full = True  # a tick label left its cell: draw everything
                        break
                    panel = [buffer[part].copy() for part in cell]
                    self.panels_drawn += 1
                self._panels[key(ax)] = panel  # the most recently used last
                for part, pixels in zip(cell, panel, strict=True):
                    self._background[part] = pixels
            else:
                buffer[...] = self._background
            self.axes_redraws += len(rescaled)
            while len(self._panels) > _CACHED_PANELS:
                self._panels.pop(next(iter(self._panels)))
        if full or self._background is None:
            canvas.draw()  # everything except the animated lines
            self._cells = self._find_cells(renderer)
            buffer = np.asarray(canvas.buffer_rgba())
            self._background = buffer.copy()
            face = np.round(np.asarray(self._face) * 255).astype(np.uint8)
            self._bases = {}
            for ax, cell in self._cells.items():
                if self._panel_fits(ax, renderer):
                    self._panels[key(ax)] = [buffer[part].copy() for part in cell]
                if ax.get_yscale() == "linear":  # the panels that rescale: ready for it
                    self._bases[ax] = self._draw_base(ax, buffer, face, renderer)
            buffer[...] = self._background
            self.full_draws += 1
        elif not rescaled:
            np.asarray(canvas.buffer_rgba())[...] = self._background
        for ax in self.axes.flat:
            for line in ax.lines:
                if line.get_animated():
                    ax.draw_artist(line)
        return _png(np.asarray(canvas.buffer_rgba()))

    def redraw(self) -> None:
        """Run both controllers with the sliders' values, update the lines, table and image."""
        start = time.perf_counter()
        self.results = self.run()
        ran = time.perf_counter()
        sc = self.scenario
        first = next(iter(self.results.values()))
        T = max(r.t.size for r in self.results.values())
        self.stride = max(1, int(math.ceil(T / _MAX_POINTS)))
        k = self.stride
        band = np.rad2deg(np.broadcast_to(np.asarray(sc.band, float), (self.robot.nv,)))
        for j in range(self.robot.nv):
            self.lines[("q_d", "", j)].set_data(first.t[::k], np.rad2deg(first.q_d[::k, j]))
            for label in _CONTROLLERS:
                r = self.results[label]
                t = r.t[::k]
                self.lines[("q", label, j)].set_data(t, np.rad2deg(r.q[::k, j]))
                self.lines[("e", label, j)].set_data(t, np.rad2deg(r.e[::k, j]))
                self.lines[("Kp", label, j)].set_data(t, r.Kp[::k, j])
                self.lines[("Kv", label, j)].set_data(t, r.Kv[::k, j])
        rescaled = self._fit_limits()
        full = False
        if self._band_deg is None or not np.array_equal(band, self._band_deg):
            for j in range(self.robot.nv):
                self._band[j].set_y(-band[j])
                self._band[j].set_height(2 * band[j])
            self._band_deg = band
            full = True
        if self._xlim != sc.t_final:
            self.axes[0, 0].set_xlim(0.0, sc.t_final)
            self._xlim = sc.t_final
            full = True
        self.metrics.value = self._metrics_table()
        tabled = time.perf_counter()
        counts = self.full_draws, self.panels_drawn
        self.image.value = self._render(full, rescaled)
        self.last_redraw = time.perf_counter() - start
        self.timings = {
            "runs": ran - start,
            "metrics": tabled - ran,
            "figure": self.last_redraw - (tabled - start),
            "full_draw": float(self.full_draws > counts[0]),
            "axes_redrawn": float(len(rescaled)),
            "panels_drawn": float(self.panels_drawn - counts[1]),
        }
        self.status.value = self.describe() + (
            f"<br><small>{html.escape(sc.description)} Two runs of {sc.t_final:g} s at "
            f"dt = {self.dt * 1e3:g} ms; redrawn in {self.last_redraw * 1e3:.0f} ms.</small>"
        )

    def describe(self) -> str:
        """One line of HTML: the scenario, the plant and both controllers' parameters."""
        p = self.params
        sc = self.scenario
        return (
            f"<b>Scenario '{html.escape(sc.name)}'</b>, plant masses ×{p['mass_scale']:.2f}, "
            f"payload {p['payload']:.1f} kg. <b>CTC</b> Kp {p['Kp']:.0f} 1/s², Kv "
            f"{p['Kv']:.0f} 1/s. <b>Fuzzy CTC</b> Kp {p['Kp_min']:.0f}-{p['Kp_max']:.0f} 1/s², "
            f"Kv {p['Kv_min']:.0f}-{p['Kv_max']:.0f} 1/s, full input at |e| = "
            f"{1 / p['G1']:.3g} deg (G1) and |e'| = {1 / p['G2']:.3g} deg/s (G2), SN/SP peak "
            f"{p['peak']:.2f}."
        )

    def _metrics_table(self) -> str:
        from ..results.metrics import compute_metrics

        sc = self.scenario
        rows = []
        for label in _CONTROLLERS:
            r = self.results[label]
            m = compute_metrics(r, band=sc.band, transient=min(sc.transient, 0.5 * float(r.t[-1])))
            settle = " / ".join(
                "never" if not np.isfinite(x) else f"{x:.3f}" for x in m.settling_time
            )
            rms = " / ".join(f"{x:.3f}" for x in np.rad2deg(m.rms_error))
            peak = " / ".join(f"{x:.0f}" for x in m.peak_torque)
            kp = f"{r.Kp.min():.0f}-{r.Kp.max():.0f}"
            note = ""
            if "diverged_at" in r.meta:
                note = f" <b>diverged at t = {r.meta['diverged_at']:.3g} s</b>"
            rows.append(
                f"<tr><td>{html.escape(label)}{note}</td><td>{settle}</td><td>{rms}</td>"
                f"<td>{peak}</td><td>{kp}</td></tr>"
            )
        head = (
            "<tr><th>controller</th><th>settling time (s), joints 1/2/3</th>"
            "<th>RMS error (deg)</th><th>peak |τ| (N m)</th><th>Kp used (1/s²)</th></tr>"
        )
        return (
            '<table style="border-collapse: collapse; font-size: 13px" cellpadding="4">'
            f"{head}{''.join(rows)}</table><small>settling: to ±{np.rad2deg(sc.band):.2g} deg "
            "and staying there; never: not within the run.</small>"
        )

    # -- changes -------------------------------------------------------------------------------

    def _changed(self, change: Any) -> None:
        if not self._hold:
            self.redraw()

    def _scenario_changed(self, change: Any) -> None:
        sc = self._scenarios[change["new"]]
        self.set(mass_scale=sc.plant_mass_scale, payload=sc.plant_payload_mass)

    def set(self, **values: float) -> None:
        """Set several sliders, then redraw once (e.g. ``explorer.set(G1=0.2, peak=0.3)``).

        ``scenario="mass"`` chooses a scenario too (and its plant mismatch, unless given).

        Raises:
            ConfigurationError: an unknown name, or a value outside its slider's range.

        """
        scenario = values.pop("scenario", None)
        unknown = sorted(set(values) - set(PARAMETERS))
        if unknown:
            raise ConfigurationError(
                f"unknown explorer parameters {unknown}; choose from {list(PARAMETERS)}"
            )
        for name, value in values.items():
            p = PARAMETERS[name]
            if not (p.low <= float(value) <= p.high):
                raise ConfigurationError(
                    f"{name} = {value!r} is outside the slider's range [{p.low}, {p.high}] "
                    f"({p.label})"
                )
        self._hold = True
        try:
            if scenario is not None:
                if scenario not in self._scenarios:
                    raise ConfigurationError(
                        f"unknown scenario {scenario!r}; choose from {list(self._scenarios)}"
                    )
                sc = self._scenarios[scenario]
                values = {"mass_scale": sc.plant_mass_scale, "payload": sc.plant_payload_mass,
                          **values}  # fmt: skip
                self.scenario_choice.value = scenario
            for name, value in values.items():
                self.sliders[name].value = float(value)
        finally:
            self._hold = False
        self.redraw()

    def reset(self) -> None:
        """Put every gain and scheduler slider back at the paper's value (plant kept)."""
        self.set(
            **{k: p.default for k, p in PARAMETERS.items() if k not in ("mass_scale", "payload")}
        )

    def send_to_viewer(self) -> Any:
        """Animate the current two runs side by side in meshcat; return the viewer.

        Uses the explorer's ``viewer`` (a live one is started on first use when none was
        given; open the link shown under the button).
        """
        if self.viewer is None:
            from .viewer import Viewer

            self.viewer = Viewer()
        self.viewer.animate(
            [self.results[c] for c in _CONTROLLERS], self.robot, labels=list(_CONTROLLERS)
        )
        url = getattr(self.viewer, "url", None)
        self.viewer_link.value = (
            f'<a href="{url}" target="_blank">open the meshcat view</a>' if url else "sent"
        )
        return self.viewer

    def snapshot(self) -> Any:
        """Return the current figure as an ``IPython.display.Image`` (a PNG in the notebook)."""
        from IPython.display import Image

        return Image(data=self.image.value, format="png")

    def _ipython_display_(self) -> None:
        from IPython.display import display

        display(self.widget)

    def __repr__(self) -> str:
        p = ", ".join(f"{k}={v:.4g}" for k, v in self.params.items())
        return f"GainExplorer(scenario={self.scenario_choice.value!r}, {p})"


def explore(
    robot: Any = None,
    *,
    scenario: Any = "paper",
    t_final: float = 2.0,
    dt: float = 1e-3,
    viewer: Any = None,
    **values: float,
) -> GainExplorer:
    """Make a live gain explorer for a notebook (show it as a cell's last expression).

    Args:
        robot: a 3-joint :class:`~puma_fuzzy.Robot` (default: the Puma 600).
        scenario: a scenario name of :data:`~puma_fuzzy.SCENARIOS` or a Scenario.
        t_final: seconds simulated per change (longer when the scenario's disturbance
            starts later, to show it).
        dt: integrator step (s).
        viewer: a :class:`~puma_fuzzy.Viewer` for the "show in meshcat" button (default:
            a live one, started on first use).
        **values: starting slider values by name (:data:`PARAMETERS`), e.g. ``G1=0.2``.

    Raises:
        MissingDependencyError: ipywidgets is not installed.
        ConfigurationError: an unknown parameter or scenario, or a value out of range.

    """
    return GainExplorer(robot, scenario=scenario, t_final=t_final, dt=dt, viewer=viewer, **values)
