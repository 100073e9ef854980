"""The ``puma-fuzzy`` command line (also ``python -m puma_fuzzy``).

Subcommands:

- ``scenarios``: list the named scenarios.
- ``simulate``: one controller on one scenario; saves the result (npz, optional CSV, PNG).
- ``compare``: every controller on one or more scenarios; writes ``metrics.json``,
  ``metrics.csv`` (after Ctrl-C: ``metrics.partial.json``/``.csv`` of the finished runs,
  marked ``"partial": true`` with the missing runs listed) and PNG figures (Figure 3
  layout, gains, torques, settling bars) to
  ``--out DIR`` and prints the table and the plain-words verdicts.
- ``animate``: a saved result as a standalone meshcat HTML page (needs puma_fuzzy.viz.viewer).

Errors a user can cause (bad arguments, output paths that are a directory, lie under a
regular file or are not writable, missing or corrupt input files, a failed write) print
``error: ...`` and exit with status 2; every file is written atomically (an earlier file
survives a failed write). Ctrl-C exits with status 130; ``compare`` first writes the
metrics of the runs that had finished.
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

from ._files import atomic_write, check_output_path
from .errors import ConfigurationError, InputError, MissingDependencyError, PumaFuzzyError

__all__ = ["build_parser", "main"]

_CONTROLLER_KEYS = ("ctc", "fuzzy", "ctc_max", "pd_g")

EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports Ctrl-C


def _say(quiet: bool, *msg: Any) -> None:
    if not quiet:
        print(*msg, file=sys.stderr, flush=True)


def _figure_format(path: str | Path) -> str:
    """Return matplotlib's format for ``path`` from its suffix (none: png), or raise."""
    from matplotlib.backend_bases import FigureCanvasBase

    fmt = Path(path).suffix.lower().lstrip(".") or "png"
    supported = FigureCanvasBase.get_supported_filetypes()
    if fmt not in supported:
        raise InputError(
            f"figure file {str(path)!r}: matplotlib cannot write {fmt!r} files; "
            f"use one of {sorted(supported)} (e.g. .png)"
        )
    return fmt


def _save_figure(fig: Any, path: str | Path, dpi: int) -> Path:
    """Save ``fig`` atomically (an earlier file survives a failed write)."""
    fmt = _figure_format(path)
    return atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, dpi=dpi), what="figure file")


def _check_output_dir(out: Path) -> None:
    """Refuse, before any run, an output directory that is a file or cannot be written."""
    if out.exists() and not out.is_dir():
        raise InputError(
            f"--out {str(out)!r} is a regular file, not a directory; give a directory "
            f"(it is created if missing)"
        )
    check_output_path(out / "metrics.json", "file in --out")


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
    from . import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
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

    p = sub.add_parser(
        "study",
        help="tune fixed gains, the fuzzy scheduler and a ramp schedule at equal budget; write "
        "JSON and PNG fronts (docs/study.md)",
    )
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--quick", action="store_true", help="a small budget (about a minute; for tests)"
    )
    p.add_argument("--trials", type=int, help="candidates per tuning run (default 192; quick 16)")
    p.add_argument(
        "--sampler",
        choices=("tpe", "cmaes", "random"),
        help="use only this optuna sampler (default: TPE and CMA-ES, which must agree)",
    )
    p.add_argument("--seed", type=int, help="seed of plants, noise and sampler (default 0)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress output")

    p = sub.add_parser(
        "build-native",
        help="build the generated dynamics of the compiled step (Pinocchio's RNEA/ABA as C; "
        "done at first use anyway: about 40 s once with g++), or say why they cannot be built",
    )
    p.add_argument("--force", action="store_true", help="rebuild even if they are built")

    p = sub.add_parser("animate", help="write a saved result as a standalone meshcat HTML page")
    p.add_argument("result", help="result file (.npz) from `puma-fuzzy simulate`")
    p.add_argument("--html", required=True, help="output HTML file")
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="playback speed the page starts at: simulated seconds per second (the page's "
        "speed choice changes it)",
    )
    p.add_argument(
        "--once",
        action="store_true",
        help="stop at the last frame with a Replay button instead of playing over and over",
    )
    return parser


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from .sim.scenarios import SCENARIOS

    for name, sc in SCENARIOS.items():
        print(f"{name:<12} {sc.description}")
    return 0


def _npz_path(out: str) -> Path:
    """Return the path ``SimulationResult.save(out)`` writes (it adds .npz when missing)."""
    p = Path(out)
    if p.suffix == ".npz" or p.is_dir():
        return p
    return p.with_suffix(p.suffix + ".npz") if p.suffix else p.with_suffix(".npz")


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .model.puma import load_puma
    from .results.metrics import compute_metrics
    from .studies.compare import make_controller

    # every output path is checked before the run, not after minutes of simulation
    check_output_path(_npz_path(args.out), "--out result file")
    if args.csv:
        check_output_path(args.csv, "--csv file")
    if args.plot:
        check_output_path(args.plot, "--plot file")
        _figure_format(args.plot)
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
        _save_figure(fig, args.plot, 110)
        plt.close(fig)
        print(f"wrote {args.plot}")
    return 0


def _write_interrupted(exc: KeyboardInterrupt, out: Path, save_results: bool) -> int:
    """After Ctrl-C in compare: write the finished runs' metrics, say so on stderr, 130."""
    partial = getattr(exc, "partial", None)
    planned = getattr(exc, "planned", "?")
    if partial is None or not partial.rows:
        print(
            f"interrupted: no run had finished; nothing written to {out}",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    # a marked partial file: never over a complete metrics.json of an earlier run
    written = [
        partial.to_json(out / "metrics.partial.json"),
        partial.to_csv(out / "metrics.partial.csv"),
    ]
    if save_results:
        for (sname, key), res in partial.results.items():
            written.append(res.save(out / f"result_{sname}_{key}.npz"))
    runs = ", ".join(f"{r.scenario}/{r.controller}" for r in partial.rows)
    kept = (
        " (metrics.json of an earlier run left as it was)"
        if (out / "metrics.json").exists()
        else ""
    )
    print(
        f"interrupted: {len(partial.rows)} of {planned} runs had finished ({runs}); wrote "
        f'{", ".join(str(p) for p in written)} (marked "partial": true, the '
        f"{len(partial.missing)} missing runs listed; no figures){kept}",
        file=sys.stderr,
    )
    return EXIT_INTERRUPTED


def _write_figures(cmp: Any, scs: list[Any], model: Any, out: Path, written: list[Path]) -> None:
    """Write the PNG figures of ``compare`` (appending each path to ``written`` once done)."""
    import matplotlib.pyplot as plt

    from .viz.plotting import plot_figure3, plot_gains, plot_settling, plot_torques

    for sc in scs:
        runs = {
            r.label: cmp.results[(sc.name, r.controller)] for r in cmp.rows if r.scenario == sc.name
        }
        fig3 = {k: v for k, v in runs.items() if any(s in k for s in ("Kp=300", "Fuzzy"))} or runs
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
            written.append(_save_figure(fig, out / fname, 100))
            plt.close(fig)  # pyplot-managed figures: free them once written


def _cmd_compare(args: argparse.Namespace) -> int:
    from .model.puma import load_puma
    from .sim.scenarios import scenario_names
    from .studies.compare import compare

    names = args.scenario or ["paper"]
    if "all" in names:
        names = scenario_names()
    keys = [k.strip() for k in args.controllers.split(",") if k.strip()]
    if not keys:
        raise ConfigurationError(
            f"--controllers {args.controllers!r} names no controller; give a comma-separated "
            f"subset of {','.join(_CONTROLLER_KEYS)}"
        )
    scs = [_scenario(n, args) for n in names]
    out = Path(args.out)
    _check_output_dir(out)
    t0 = time.perf_counter()
    model = load_puma()
    try:
        cmp = compare(
            scs,
            keys,
            model=model,
            equal_peak=args.equal_peak,
            quiet=args.quiet,
            progress=None if args.quiet else (lambda msg: _say(False, f"  running {msg}")),
            progress_bar=False,  # the CLI prints one line per run instead
        )
    except KeyboardInterrupt as exc:
        return _write_interrupted(exc, out, args.save_results)
    written: list[Path] = []
    try:
        written += [cmp.to_json(out / "metrics.json"), cmp.to_csv(out / "metrics.csv")]
        for stale in ("metrics.partial.json", "metrics.partial.csv"):  # an earlier Ctrl-C's
            (out / stale).unlink(missing_ok=True)
        if args.save_results:
            for (sname, key), res in cmp.results.items():
                written.append(res.save(out / f"result_{sname}_{key}.npz"))
        if args.plots:
            _write_figures(cmp, scs, model, out, written)
    except KeyboardInterrupt:
        print(
            f"interrupted while writing files (every run had finished); complete: "
            f"{', '.join(p.name for p in written) or 'none'}; run again for the rest",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    print(cmp.table())
    print()
    for line in cmp.verdicts():
        print(line)
    for name, fit in cmp.equal_peak.items():
        scales = "/".join(f"{v:.3f}" for v in fit.scale)
        state = "matched" if fit.matched else "NOT matched"
        print(f"equal-peak gain scales s_j (Kp = 300 s^2, Kv = 35 s), {name}: {scales} ({state})")
    print()
    print(
        f"wrote {len(written)} files to {out} in {time.perf_counter() - t0:.1f} s: "
        + ", ".join(p.name for p in written)
    )
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from .studies.study import QUICK, STANDARD, run_study

    out = Path(args.out)
    _check_output_dir(out)
    settings = QUICK if args.quick else STANDARD
    if args.trials is not None and args.trials < 1:
        raise ConfigurationError(f"--trials must be >= 1; got {args.trials}")
    if args.trials is not None:
        settings = replace(settings, n_trials=args.trials)
    if args.sampler is not None:
        settings = replace(settings, samplers=(args.sampler,))
    if args.seed is not None:
        settings = replace(settings, seed=args.seed)
    report = run_study(settings, out, log=None if args.quiet else (lambda m: _say(False, m)))
    _say(args.quiet, f"wrote {out / 'study.json'} and {len(report['figures'])} figures in "
         f"{report['seconds']:.0f} s")  # fmt: skip
    print(report["verdict"])
    return 0


def _cmd_build_native(args: argparse.Namespace) -> int:
    from .model import native

    native.build(force=args.force)
    print(native.status())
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
    html = Path(args.html)
    if html.suffix.lower() not in (".html", ".htm"):
        raise InputError(f"--html {args.html!r} must end in .html; e.g. {str(html) + '.html'!r}")
    check_output_path(html, "--html file")
    res = SimulationResult.load(args.result)
    path = export(res, html, speed=args.speed, loop=not args.once)
    print(f"wrote {path}")
    return 0


_COMMANDS = {
    "scenarios": _cmd_scenarios,
    "simulate": _cmd_simulate,
    "compare": _cmd_compare,
    "study": _cmd_study,
    "build-native": _cmd_build_native,
    "animate": _cmd_animate,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``puma-fuzzy``; return the exit status.

    0: done. 2: an error the user can fix (bad argument, path or input file, a failed
    write such as a full disk): one ``error: ...`` line on stderr, no traceback.
    130: interrupted by Ctrl-C (``compare`` first writes the finished runs).
    """
    args = build_parser().parse_args(argv)
    try:
        return _COMMANDS[args.command](args)
    except PumaFuzzyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. disk full while writing; earlier files are intact
        print(f"error: {exc}; files written before are unchanged", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted (Ctrl-C); files already written are complete", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
