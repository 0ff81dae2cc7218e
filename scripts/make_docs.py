"""Regenerate every output block of README.md and docs/*.md from real runs.

An output block is a fenced ``console`` block between two markers:

    <!-- output: NAME -->
    ```console
    $ twin ...
    what it printed
    ```
    <!-- /output -->

BLOCKS below lists, for each NAME, the commands whose output it shows. They run in that
order in one folder, emptied first (later blocks read what earlier ones wrote: the tour's
record, a plug-in file), each ``twin`` command as ``python -m twin`` of this checkout.
A block shows what the command printed on stdout (its progress on stderr is left out),
or on stderr for a refusal. Nothing but the timing figures, such as diagnose's
``(3.1 s)``, differs from one run to the next: the seeds are fixed and the files are
byte-identical. (That is checked on one machine; a CPU with other vector units may round
differently, which can move the last digits of a parameter fitted at the noise level.)

Blocks hold a command's stdout: a line that appears only sometimes (a compilation, a
progress bar) belongs on stderr, or the block depends on the cache.

    python scripts/make_docs.py           rewrite every block from a fresh run
    python scripts/make_docs.py --check   rewrite nothing; list the blocks that differ
                                          from a fresh run (timings aside), exit status 1

tests/test_docs.py runs the check (marked slow).
"""
from __future__ import annotations

import argparse
import contextlib
import gzip
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MARKER = re.compile(r"(<!-- output: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /output -->)", re.S)
TIMING = re.compile(r"\(\d+(?:\.\d+)? s\)")       # a run's own duration, "(3.1 s)"
TOUR = "--rpm 2304 --duration 16 --effects ump --set ump.scale=1.3 --set ump.field_angle=1.0"
DAQ_COLUMNS = "--columns t=Zeit,x1=CH1,y1=CH2,x2=CH3,y2=CH4,keyphasor=KP"


@dataclass(frozen=True)
class Command:
    text: str                  # as shown after "$ ": twin ..., cat F, head -n N F, gzip -dc F | head -n N
    stream: str = "stdout"     # what the block shows: "stdout" or "stderr"
    status: int = 0            # the exit status the command must end with


def doc_files() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def plugin_file(work: Path) -> None:
    """cross_stiffness.py: the python block of docs/plugins.md, as a user saves it."""
    text = (ROOT / "docs" / "plugins.md").read_text()
    (work / "cross_stiffness.py").write_text(re.search(r"```python\n(.*?)```", text, re.S).group(1))


def daq_files(work: Path) -> None:
    """daq.csv, the tour's record as a DAQ might export it: 2 s, semicolons and decimal
    commas, its own column names, a row of units (um), an analogue keyphasor (5-sample
    pulses of 5 V) and no speed column; daq_bad.csv, the same with 'n/a' on line 10."""
    with gzip.open(work / "run.csv.gz", "rt") as f:
        header = f.readline().strip().split(",")
        rows = np.loadtxt(f, delimiter=",", max_rows=10000)
    col = {name: rows[:, header.index(name)] for name in ("t", "x1", "y1", "x2", "y2", "keyphasor")}
    pulse = np.convolve(col["keyphasor"], np.ones(5))[: len(rows)] > 0
    volts = np.where(pulse, 5.0, 0.2)
    lines = ["# exported by the DAQ", "Zeit;CH1;CH2;CH3;CH4;KP", "s;um;um;um;um;V"]
    for i in range(len(rows)):
        fields = [f"{col['t'][i]:.4f}", *(f"{col[c][i] * 1e6:.4f}" for c in ("x1", "y1", "x2", "y2")),
                  f"{volts[i]:.2f}"]
        lines.append(";".join(fields).replace(".", ","))
    (work / "daq.csv").write_text("\n".join(lines) + "\n")
    bad = list(lines)
    fields = bad[9].split(";")
    fields[2] = "n/a"
    bad[9] = ";".join(fields)
    (work / "daq_bad.csv").write_text("\n".join(bad) + "\n")


# name -> (what to prepare in the folder first, the commands); run in this order
BLOCKS: dict[str, tuple] = {
    "tour-simulate": (None, [Command(f"twin simulate {TOUR} --noise-um 0.3 --offset-um 5 --seed 1 --out run.csv.gz")]),
    "tour-compare": (None, [Command("twin compare run.csv.gz")]),
    "tour-diagnose": (None, [Command("twin diagnose run.csv.gz --apply fitted.toml")]),
    "tour-compare-after": (None, [Command("twin compare run.csv.gz --machine fitted.toml | head -n 5")]),
    "format-head": (None, [Command("gzip -dc run.csv.gz | head -n 3")]),
    "format-sidecar": (None, [Command("cat run.json")]),
    "format-daq": (daq_files, [Command("head -n 5 daq.csv"),
                               Command(f"twin compare daq.csv {DAQ_COLUMNS} | head -n 5")]),
    "format-daq-refused": (None, [Command(f"twin compare daq_bad.csv {DAQ_COLUMNS}", stream="stderr", status=2)]),
    "plugin-run": (plugin_file, [
        Command("twin simulate --plugin cross_stiffness.py --effects cross_stiffness "
                "--set cross_stiffness.k_xy=15000 --rpm 2304 --duration 4 --noise-um 0.3 --offset-um 5 "
                "--seed 1 --out cs.csv.gz"),
        Command("twin diagnose cs.csv.gz --plugin cross_stiffness.py --apply cs_fitted.toml"),
        Command("twin compare cs.csv.gz --plugin cross_stiffness.py --machine cs_fitted.toml | head -n 5")]),
    "toolkit-modes": (None, [Command("twin modes")]),
    "toolkit-stability": (None, [Command("twin stability")]),
    "toolkit-unstable": (None, [Command("twin modes --set controller.gain=0.01", stream="stderr", status=3)]),
    "toolkit-campbell": (None, [Command("twin campbell --to 6000 --points 13")]),
    "toolkit-spin": (None, [Command("twin spin --from 3600 --to 1600 --rate 200 --noise-um 0.3 --seed 1 "
                                    "--out spin.csv.gz"),
                            Command("twin bode spin.csv.gz")]),
    "toolkit-identify": (None, [Command("twin simulate --rpm 0 --inject b1x:multisine:0.1 --effects amplifier_lag "
                                        "--set amplifier_lag.bandwidth_hz=1200 --inject-band 10:2000 --duration 1.2 --fs 10000 "
                                        "--noise-um 0.1 --seed 1 --out inj.csv.gz"),
                                Command("twin identify inj.csv.gz --apply updated.toml")]),
}


def run(command: Command, work: Path) -> str:
    """What ``command`` printed, run in ``work``; a command that ends with another exit
    status than it should is an error (its output said)."""
    text, head = command.text, None
    if m := re.fullmatch(r"(.*) \| head -n (\d+)", text):
        text, head = m[1], int(m[2])
    argv = shlex.split(text)
    if argv[0] == "twin":
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
        proc = subprocess.run([sys.executable, "-m", "twin", *argv[1:]], cwd=work, env=env, capture_output=True,
                              text=True)
        if proc.returncode != command.status:
            raise RuntimeError(f"{command.text}: exit status {proc.returncode}, not {command.status}\n"
                               f"{proc.stdout}{proc.stderr}")
        out = proc.stdout if command.stream == "stdout" else proc.stderr
    elif argv[0] == "cat":
        out = (work / argv[1]).read_text()
    elif argv[:2] == ["gzip", "-dc"]:
        out = gzip.open(work / argv[2], "rt").read()
    elif argv[:2] == ["head", "-n"]:
        out = (work / argv[3]).read_text()
        head = int(argv[2])
    else:
        raise ValueError(f"{command.text}: not a command this script runs")
    if head is not None:
        out = "".join(out.splitlines(keepends=True)[:head])
    return out if out.endswith("\n") or not out else out + "\n"


def render(commands: list[Command], outputs: list[str]) -> str:
    """The block's text: each command after "$ ", then what it printed (lines without
    trailing blanks, which editors strip)."""
    body = "".join(f"$ {c.text}\n{o}" for c, o in zip(commands, outputs))
    return "```console\n" + "".join(ln.rstrip() + "\n" for ln in body.splitlines()) + "```\n"


@contextlib.contextmanager
def work_folder():
    """The folder the commands run in: the same path every time, emptied before and after,
    one run of this script (or of its test) at a time. The same path because a plug-in
    file's compiled laws are cached by where the file is: in a new folder each time, the
    plug-in's commands would compile them again (~10 s)."""
    import fcntl
    import getpass
    import shutil

    work = Path(tempfile.gettempdir()) / f"twin-docs-{getpass.getuser()}"
    with open(work.with_name(work.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        shutil.rmtree(work, ignore_errors=True)
        work.mkdir()
        try:
            yield work
        finally:
            shutil.rmtree(work, ignore_errors=True)


def generate(names=None, log=print) -> dict[str, str]:
    """Every block (or those of ``names``) from a fresh run: name -> its text."""
    out = {}
    with work_folder() as work:
        for name, (prepare, commands) in BLOCKS.items():
            if prepare is not None:
                prepare(work)
            t0 = time.monotonic()
            outputs = [run(c, work) for c in commands]
            log(f"{name} ({time.monotonic() - t0:.1f} s): {'; '.join(c.text for c in commands)}")
            if names is None or name in names:
                out[name] = render(commands, outputs)
    return out


def blocks_in(text: str) -> dict[str, str]:
    return {m["name"]: m["body"] for m in MARKER.finditer(text)}


def normalised(text: str) -> str:
    return TIMING.sub("(… s)", text)


def check_markers() -> list[str]:
    """What is wrong with the markers: a block in a file that no command makes, one made
    for no file, or one in two places."""
    seen: dict[str, Path] = {}
    problems = []
    for path in doc_files():
        for name in blocks_in(path.read_text()):
            if name in seen:
                problems.append(f"{path.name}: block {name!r} is also in {seen[name].name}")
            seen[name] = path
            if name not in BLOCKS:
                problems.append(f"{path.name}: block {name!r} has no commands in scripts/make_docs.py")
    problems += [f"block {name!r} is in no file" for name in BLOCKS if name not in seen]
    return problems


def stale(fresh: dict[str, str]) -> list[str]:
    """The blocks whose text in the files is not what a fresh run printed (timings aside)."""
    out = []
    for path in doc_files():
        for name, body in blocks_in(path.read_text()).items():
            if name in fresh and normalised(body) != normalised(fresh[name]):
                out.append(f"{path.relative_to(ROOT)}: {name}")
    return out


def write(fresh: dict[str, str]) -> list[Path]:
    """Each block that differs from a fresh run (timings aside) rewritten: the files changed."""
    def block(m):
        body = fresh.get(m["name"], m["body"])
        return m[1] + (m["body"] if normalised(body) == normalised(m["body"]) else body) + m[4]

    changed = []
    for path in doc_files():
        text = path.read_text()
        new = MARKER.sub(block, text)
        if new != text:
            path.write_text(new)
            changed.append(path)
    return changed


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--check", action="store_true", help="rewrite nothing; list the stale blocks (exit status 1)")
    args = p.parse_args(argv)
    problems = check_markers()
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 1
    fresh = generate(log=lambda s: print(s, file=sys.stderr))
    if args.check:
        bad = stale(fresh)
        print("\n".join(f"stale: {b}" for b in bad) or "every output block is current")
        return 1 if bad else 0
    for path in write(fresh):
        print(f"rewrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
