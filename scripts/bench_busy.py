"""The benchmarks' other core: each figure is measured quiet and again beside one busy
process, which a benchmark starts and stops itself (``one_core_busy``). Run on its own, this
measures what one busy core costs a fixed single-threaded numpy workload on this machine.

    python scripts/bench_busy.py
"""
import contextlib
import os
import subprocess
import sys
import time

SPIN = "while True: pass"


@contextlib.contextmanager
def one_core_busy():
    """A spinning Python process for the duration of the block, then stopped and reaped."""
    spinner = subprocess.Popen([sys.executable, "-c", SPIN], stdin=subprocess.DEVNULL)
    try:
        time.sleep(0.3)   # running before the measurement starts
        yield spinner
    finally:
        spinner.kill()
        spinner.wait()


def quiet_and_busy(measure):
    """(measure() on the machine as it is, measure() with one other core busy)."""
    quiet = measure()
    with one_core_busy():
        busy = measure()
    return quiet, busy


def load_line() -> str:
    """What else the machine was doing: its load averages, and its cores."""
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def best_of(fn, repeats: int):
    """The smallest of ``repeats`` calls of fn() (seconds or any figure where less is better)."""
    return min(fn() for _ in range(repeats))


def _workload() -> float:
    import numpy as np
    a = np.random.default_rng(0).normal(size=(200, 200))
    t0 = time.perf_counter()
    for _ in range(200):
        np.linalg.solve(a, a[0])
    return time.perf_counter() - t0


def main():
    from threadpoolctl import threadpool_limits
    print(load_line())
    with threadpool_limits(1):
        quiet, busy = quiet_and_busy(lambda: best_of(_workload, 5))
    print(f"200 solves of 200x200, one BLAS thread: {quiet * 1e3:.1f} ms quiet, {busy * 1e3:.1f} ms with one other "
          f"core busy, busy / quiet = {busy / quiet:.2f}")


if __name__ == "__main__":
    main()


#: Python that prints, last on stderr, the process's own peak resident size in kB: VmHWM
#: from /proc (Linux), which a new program starts afresh. getrusage's ru_maxrss does not:
#: a child forked from a large benchmark process reports the parent's peak if its own is
#: lower (a 1.2 GB parent made an idle child read 1.2 GB)
PEAK_KB = ("import sys; print(next((int(line.split()[1]) for line in open('/proc/self/status') "
           "if line.startswith('VmHWM')), None) or __import__('resource').getrusage(__import__('resource').RUSAGE_SELF)"
           ".ru_maxrss, file=sys.stderr)")
#: ``python -c CLI args`` runs twin's command line, then prints its peak as PEAK_KB does
CLI = "import sys; from twin.cli.main import main; rc = main(sys.argv[1:]); " + PEAK_KB + "; sys.exit(rc)"
