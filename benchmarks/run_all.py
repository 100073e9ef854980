"""Run every benchmark in one command: fuzzy engine, simulations, dask, tuner, gain explorer.

    python benchmarks/run_all.py [--rtb-python PATH] [--quick]   # about 15 minutes on 2 cores

``--rtb-python`` (or ``$RTB_PYTHON``) names the interpreter of a separate venv with
``roboticstoolbox-python`` for the simulation peer; ``--quick`` shortens the simulation,
distributed and tuner runs (bench_distributed.py needs the extra ``[distributed]``).
Each script runs with this interpreter, one after the other (they would compete for the
cores otherwise). Exit status: non-zero if a script failed.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rtb-python", default=os.environ.get("RTB_PYTHON"))
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    sim = [os.path.join(HERE, "bench_simulation.py")]
    if args.rtb_python:
        sim += ["--rtb-python", args.rtb_python]
    if args.quick:
        sim.append("--quick")
    dist = [os.path.join(HERE, "bench_distributed.py")] + (["--quick"] if args.quick else [])
    tune = [os.path.join(HERE, "bench_tune.py")] + (["--quick"] if args.quick else [])
    explorer = [os.path.join(HERE, "bench_explorer.py")] + (
        ["--changes", "20"] if args.quick else []
    )
    scripts = [[os.path.join(HERE, "bench_fuzzy.py")], sim, dist, tune, explorer]
    failed = 0
    for cmd in scripts:
        name = os.path.basename(cmd[0])
        print(f"==== {name} " + "=" * (60 - len(name)), flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call([sys.executable, *cmd])
        print(f"==== {name}: exit {rc}, {time.perf_counter() - t0:.0f} s\n", flush=True)
        failed += rc != 0
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
