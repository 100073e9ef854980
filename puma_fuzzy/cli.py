"""The ``puma-fuzzy`` command line (also ``python -m puma_fuzzy``).

Subcommands:

- ``scenarios``: list the named scenarios.
- ``simulate``: one controller on one scenario; saves the result (npz, optional CSV, PNG).
- ``compare``: every controller on one or more scenarios; writes ``metrics.json``,
  ``metrics.csv`` and PNG figures (Figure 3 layout, gains, torques, settling bars) to
  ``--out DIR`` and prints the table and the plain-words verdicts.
- ``animate``: a saved result as a standalone meshcat HTML page (needs puma_fuzzy.viz.viewer).

Errors of the toolkit print ``error: ...`` and exit with status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .errors import MissingDependencyError, PumaFuzzyError

__all__ = ["build_parser", "main"]

_CONTROLLER_KEYS = ("ctc", "fuzzy", "ctc_max", "pd_g")


def _say(quiet: bool, *msg: Any) -> None:
    if not quiet:
        print(*msg, file=sys.stderr, flush=True)


def _scenario(name: str, args: argparse.Namespace) -> Any:
    from .sim.scenarios import get_scenario

    sc = get_scenario(name)
    changes = {}
    for field in ("t_final", "dt", "integrator", "control", "control_dt"):
        value = getattr(args, field, None)
        if value is not None:
            changes[field] = value
    if getattr(args, "saturate", False):
        changes["torque_limit"] = "urdf"
    if "t_final" in changes and sc.transient >= changes["t_final"]:
        changes["transient"] = changes["t_final"] / 2  # keep an "after the transient" window
    return dataclasses.replace(sc, **changes) if changes else sc


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--t-final", dest="t_final", type=float, help="duration (s), default per scenario"
    )
    p.add_argument("--dt", type=float, help="integrator step (s), default 1e-3")
    p.add_argument("--integrator", choices=("euler", "rk4"), help="default: semi-implicit euler")
    p.add_argument("--control", choices=("continuous", "zoh"), help="default: continuous")
    p.add_argument(
        "--control-dt", dest="control_dt", type=float, help="control period (s) with --control zoh"
    )
    p.add_argument("--saturate", action="store_true", help="clip torques at the URDF effort limits")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress output")


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of ``puma-fuzzy``."""
    parser = argparse.ArgumentParser(
        prog="puma-fuzzy",
        description="Computed torque control of a Puma 600, classical and fuzzy "
        "(Pinocchio dynamics).",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    sub.add_parser("scenarios", help="list the named scenarios")

    p = sub.add_parser("simulate", help="simulate one controller on one scenario")
    p.add_argument("--scenario", default="paper", help="scenario name (default paper)")
    p.add_argument("--controller", default="fuzzy", choices=_CONTROLLER_KEYS)
    p.add_argument("--out", default="result.npz", help="result file (.npz), default result.npz")
    p.add_argument("--csv", help="also write the result as CSV here")
    p.add_argument("--plot", help="also write Figure-3-style PNG here")
    _add_run_options(p)

    p = sub.add_parser("compare", help="compare controllers on scenarios; write JSON, CSV, PNG")
    p.add_argument(
        "--scenario", action="append", help="scenario name, repeatable, or 'all' (default paper)"
    )
    p.add_argument(
        "--controllers",
        default=",".join(_CONTROLLER_KEYS),
        help=f"comma-separated subset of {','.join(_CONTROLLER_KEYS)}",
    )
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--no-equal-peak",
        dest="equal_peak",
        action="store_false",
        help="skip the equal-peak-torque CTC baseline (bisection, ~14 extra runs)",
    )
    p.add_argument("--no-plots", dest="plots", action="store_false", help="skip the PNG figures")
    p.add_argument("--save-results", action="store_true", help="also save every run as .npz")
    _add_run_options(p)

    p = sub.add_parser("animate", help="write a saved result as a standalone meshcat HTML page")
    p.add_argument("result", help="result file (.npz) from `puma-fuzzy simulate`")
    p.add_argument("--html", required=True, help="output HTML file")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed factor")
    return parser


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from .sim.scenarios import SCENARIOS

    for name, sc in SCENARIOS.items():
        print(f"{name:<12} {sc.description}")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .model.puma import load_puma
    from .results.metrics import compute_metrics
    from .studies.compare import make_controller

    sc = _scenario(args.scenario, args)
    model = load_puma()
    plant = sc.plant(model)
    ctrl = make_controller(args.controller, model, sc)
    _say(
        args.quiet,
        f"simulating {ctrl.name} on scenario '{sc.name}' "
        f"({sc.t_final:g} s, dt={sc.dt:g} s, {sc.integrator})",
    )
    t0 = time.perf_counter()
    res = sc.run(ctrl, plant, quiet=args.quiet)
    wall = time.perf_counter() - t0
    path = res.save(args.out)
    m = compute_metrics(res, band=sc.band, transient=sc.transient)
    print(
        f"wrote {path}  ({res.n_samples - 1} steps in {wall:.2f} s, "
        f"{(res.n_samples - 1) / wall:.0f} steps/s)"
    )
    print("settling time (s): " + " / ".join(f"{x:.3f}" for x in m.settling_time))
    print("RMS error (deg):   " + " / ".join(f"{x * 57.29577951308232:.4f}" for x in m.rms_error))
    print("peak |tau| (N m):  " + " / ".join(f"{x:.1f}" for x in m.peak_torque))
    if args.csv:
        print(f"wrote {res.to_csv(args.csv)}")
    if args.plot:
        import matplotlib.pyplot as plt

        from .viz.plotting import plot_figure3

        fig = plot_figure3({ctrl.name: res}, band=sc.band)
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=110)
        plt.close(fig)
        print(f"wrote {args.plot}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    import matplotlib.pyplot as plt

    from .model.puma import load_puma
    from .sim.scenarios import scenario_names
    from .studies.compare import compare
    from .viz.plotting import plot_figure3, plot_gains, plot_settling, plot_torques

    names = args.scenario or ["paper"]
    if "all" in names:
        names = scenario_names()
    keys = [k.strip() for k in args.controllers.split(",") if k.strip()]
    scs = [_scenario(n, args) for n in names]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    model = load_puma()
    cmp = compare(
        scs,
        keys,
        model=model,
        equal_peak=args.equal_peak,
        quiet=args.quiet,
        progress=None if args.quiet else (lambda msg: _say(False, f"  running {msg}")),
    )
    written = [cmp.to_json(out / "metrics.json"), cmp.to_csv(out / "metrics.csv")]
    if args.plots:
        for sc in scs:
            runs = {
                r.label: cmp.results[(sc.name, r.controller)]
                for r in cmp.rows
                if r.scenario == sc.name
            }
            fig3 = {
                k: v for k, v in runs.items() if any(s in k for s in ("Kp=300", "Fuzzy"))
            } or runs
            figs = {
                f"figure3_{sc.name}.png": plot_figure3(fig3, band=sc.band),
                f"figure3_all_{sc.name}.png": plot_figure3(runs, band=sc.band),
                # PD+G gains are in N m/rad, not 1/s^2: left out of the CTC gain plot
                f"gains_{sc.name}.png": plot_gains(
                    {
                        r.label: cmp.results[(sc.name, r.controller)]
                        for r in cmp.rows
                        if r.scenario == sc.name and r.controller != "pd_g"
                    },
                ),
                f"torques_{sc.name}.png": plot_torques(runs, tau_max=model.tau_max),
                f"settling_{sc.name}.png": plot_settling(cmp, sc.name),
            }
            for fname, fig in figs.items():
                fig.savefig(out / fname, dpi=100)
                written.append(out / fname)
                plt.close(fig)  # pyplot-managed figures: free them once written
    if args.save_results:
        for (sname, key), res in cmp.results.items():
            written.append(res.save(out / f"result_{sname}_{key}.npz"))
    print(cmp.table())
    print()
    for line in cmp.verdicts():
        print(line)
    if cmp.equal_peak:
        print(
            "equal-peak-torque gain scale s (Kp = 300 s^2, Kv = 35 s): "
            + ", ".join(f"{k}: {v:.3f}" for k, v in cmp.equal_peak.items())
        )
    print()
    print(
        f"wrote {len(written)} files to {out} in {time.perf_counter() - t0:.1f} s: "
        + ", ".join(p.name for p in written)
    )
    return 0


def _cmd_animate(args: argparse.Namespace) -> int:
    from .results.result import SimulationResult

    try:
        viewer = importlib.import_module("puma_fuzzy.viz.viewer")
    except ImportError as exc:
        raise MissingDependencyError(
            f"`puma-fuzzy animate` needs puma_fuzzy.viz.viewer (meshcat), which could not be "
            f"imported: {exc}; install meshcat (`pip install meshcat`)"
        ) from exc
    export = getattr(viewer, "export_html", None)
    if export is None:
        raise MissingDependencyError(
            "puma_fuzzy.viz.viewer has no export_html(); update puma_fuzzy to animate results"
        )
    res = SimulationResult.load(args.result)
    path = export(res, args.html, speed=args.speed)
    print(f"wrote {path}")
    return 0


_COMMANDS = {
    "scenarios": _cmd_scenarios,
    "simulate": _cmd_simulate,
    "compare": _cmd_compare,
    "animate": _cmd_animate,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``puma-fuzzy``; return the exit status (0 ok, 2 on a toolkit error)."""
    args = build_parser().parse_args(argv)
    try:
        return _COMMANDS[args.command](args)
    except PumaFuzzyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
