"""twin demo: the main job on the reference machine: simulate, diagnose, record."""
from __future__ import annotations

import time
from pathlib import Path

from twin.cli.options import plugin_opt
from twin.cli.output import recording
from twin.cli.running import check_speeds
from twin.core.errors import UsageError
from twin.core.machine import Machine
from twin.core.progress import StageProgress
from twin.core.slip import slip_hz

NAME = "demo"
HIDDEN_PULL = {"scale": 1.3, "field_angle": 1.0}


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="the main job on the reference machine: simulate, diagnose, record")
    s.add_argument("--out-dir", default="twin-demo",
                   help="folder for the demo's files (default twin-demo; it ignores itself in a git checkout)")
    s.add_argument("--rpm", type=float, default=2304.0, help="shaft speed, rpm (default 2304)")
    s.add_argument("--duration", type=float, default=16.0,
                   help="recorded time, s (default 16; at least one beat period 1/f_slip of the hidden pull)")
    plugin_opt(s)
    s.set_defaults(func=run)


def run(args) -> int:
    """Simulate the reference machine with a hidden pull, diagnose it, and show the error fall."""
    from twin.analysis import measurement

    ref = Machine.reference()
    check_speeds(ref, [], rpm=args.rpm)
    beat_s = 1.0 / slip_hz(ref, args.rpm)
    if not args.duration >= beat_s:
        raise UsageError(f"--duration {args.duration:g}: shorter than one beat period of the hidden pull "
                         f"(1/f_slip = {beat_s:.1f} s at {args.rpm:g} rpm); the diagnosis cannot find it in less")
    out = demo_folder(args.out_dir)
    meas = measurement.read(simulate_hidden_pull(ref, args.rpm, args.duration, out / "demo_measurement.csv.gz"), ref)
    before = compare_with_the_plain_model(meas, ref)
    diagnosis = diagnose_the_record(meas, ref)
    show_the_fitted_machine(meas, ref, diagnosis, before, out)
    if recording().available():
        path = out / "demo.rrd"
        recording().save_diagnosis(meas, diagnosis, path)
        print(f"    recording: {path} (open it with: twin view {path})")
    return 0


def demo_folder(name) -> Path:
    """The demo's folder, made, with a .gitignore: its outputs never show up as untracked
    files of a checkout."""
    out = Path(name)
    out.mkdir(parents=True, exist_ok=True)
    ignore = out / ".gitignore"
    if not ignore.exists():
        ignore.write_text("# written by twin demo: everything here is an output\n*\n")
    return out


def simulate_hidden_pull(ref, rpm: float, duration: float, path: Path) -> Path:
    """Step 1: the reference machine with the motor's pull hidden in it, as a measurement file."""
    from twin.analysis import measurement
    from twin.io.runs import RunPlan, controller_keys, run_to_file, sidecar
    from twin.sim.engine import Options

    hidden = ref.with_effects({"ump": HIDDEN_PULL})
    print(f"1/4 simulating the reference spindle at {rpm:g} rpm for {duration:g} s, "
          "with the motor's pull hidden in it (scale 1.3)")
    t0 = time.monotonic()
    with StageProgress.for_command(prefix="    ") as progress:
        plan = RunPlan(rpm=rpm, duration=duration, settle=2.0, options=Options(progress=progress),
                       noise_um=0.3, offset_um=5.0, seed=1)
        run_to_file(hidden, ["ump"], plan, path, sidecar("twin demo: hidden ump", hidden, ["ump"], plan,
                                                         extra=controller_keys(hidden, plan)))
    print(f"    wrote {path} ({time.monotonic() - t0:.1f} s)")
    return path


def compare_with_the_plain_model(meas, ref):
    """Step 2: the record against the machine file's model, which lacks the pull."""
    from twin.analysis.compare import compare

    print("2/4 comparing with the plain model (amb + unbalance)")
    with StageProgress.for_command(prefix="    ") as progress:
        before = compare(meas, ref, [], progress=progress)
    print(indented(before.format()))
    return before


def diagnose_the_record(meas, ref):
    """Step 3: the diagnosis, with its progress and its time."""
    from twin.analysis.diagnosis import diagnose

    print("3/4 diagnosing")
    t0 = time.monotonic()
    with StageProgress(prefix="    ") as progress:
        diagnosis = diagnose(meas, ref, [], progress=progress)
    print(indented(diagnosis.format()))
    print(f"    ({time.monotonic() - t0:.1f} s)")
    return diagnosis


def show_the_fitted_machine(meas, ref, diagnosis, before, out: Path) -> None:
    """Step 4: the machine with the verdict's effects fitted, written, and the error it leaves."""
    from twin.analysis.compare import compare
    from twin.analysis.diagnosis import applied_machine

    fitted = applied_machine(diagnosis, ref)
    if fitted is None:
        print("4/4 nothing significant found")
        return
    (out / "demo_fitted.toml").write_text(fitted.to_toml())
    after = compare(meas, fitted, list(fitted.effects))
    print(f"4/4 with {', '.join(diagnosis.verdict)} added: NRMSE {before.nrmse:.4f} -> {after.nrmse:.4f} "
          f"(noise floor {after.noise_floor_nrmse:.4f}); fitted machine in {out / 'demo_fitted.toml'}")


def indented(text: str) -> str:
    return "    " + text.replace("\n", "\n    ")
