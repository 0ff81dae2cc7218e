"""Benchmark: ``twin simulate --rpm 2000 --duration 3`` as a whole process (start-up, the
default 3 s of settling, 3 s recorded and written, the default step: the engine's
Options.dt, 2e-4 s), the same at half the step, with a warm kernel cache, beside a bare
interpreter that imports numpy and mujoco, and ``twin --help``; quiet and with one other core
busy. Goals: twin simulate <= 1.0 s, twin --help <= 0.3 s.

Each figure is the median of ``--runs`` runs after a warm-up run (which fills the kernel
cache and the bytecode cache: the child processes write their .pyc to a temporary folder,
as an installed package has them, even where PYTHONDONTWRITEBYTECODE is set).

    python scripts/bench_startup.py [--runs 5]
"""
import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_busy import load_line, quiet_and_busy

GOAL_S, HELP_GOAL_S = 1.0, 0.3
HELP = "twin --help"


def timed(args, env) -> tuple[float, float]:
    """(wall s, peak resident MB) of one child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    subprocess.run(args, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    return wall, max(before, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024


def median_of(args, env, runs) -> tuple[float, float, float]:
    """(median, min, max) wall s of ``runs`` runs."""
    walls = [timed(args, env)[0] for _ in range(runs)]
    return statistics.median(walls), min(walls), max(walls)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    print(load_line())
    with tempfile.TemporaryDirectory() as d:
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        env["PYTHONPYCACHEPREFIX"] = str(Path(d) / "pycache")
        out = str(Path(d) / "run.csv.gz")
        bare = "python -c 'import numpy, mujoco'"
        commands = {
            "twin simulate --rpm 2000 --duration 3": [sys.executable, "-m", "twin", "simulate", "--rpm", "2000",
                                                      "--duration", "3", "--out", out],
            "  the same with --dt 1e-4 (half the default step)": [
                sys.executable, "-m", "twin", "simulate", "--rpm", "2000", "--duration", "3", "--dt", "1e-4",
                "--out", out],
            bare: [sys.executable, "-c", "import numpy, mujoco"],
            HELP: [sys.executable, "-m", "twin", "--help"],
        }
        for args in commands.values():
            timed(args, env)     # warm-up: kernel cache, bytecode
        rows = quiet_and_busy(lambda: {name: median_of(args, env, a.runs) for name, args in commands.items()})
    for label, row in zip(("quiet", "with one other core busy"), rows):
        print(f"{label} (median of {a.runs}, min-max):")
        for name, (med, lo, hi) in row.items():
            print(f"  {name:55s} {med:6.3f} s  ({lo:.3f}-{hi:.3f})")
        main_cmd = next(iter(row))
        print(f"  twin simulate / goal ({GOAL_S:g} s) = {row[main_cmd][0] / GOAL_S:.2f}; "
              f"/ the bare interpreter = {row[main_cmd][0] / row[bare][0]:.1f}; "
              f"twin --help / goal ({HELP_GOAL_S:g} s) = {row[HELP][0] / HELP_GOAL_S:.2f}")
    print(f"busy / quiet, twin simulate: {rows[1][next(iter(rows[1]))][0] / rows[0][next(iter(rows[0]))][0]:.2f}")


if __name__ == "__main__":
    main()
