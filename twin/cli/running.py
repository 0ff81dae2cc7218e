"""Running the twin from a command: simulate, stream, add probe errors, write the outputs."""
from __future__ import annotations

import sys

from twin.analysis import measurement
from twin.core.catalogue import lookup, origin
from twin.core.errors import UsageError
from twin.linear.stability import require_stable_over
from twin.sim.currents import with_currents
from twin.sim.engine import SimulationError, controller_options, simulate
from twin.sim.sensors import add_sensor_errors


def run_to_outputs(args, machine, names, command, *, rpm, rpm_end, duration, options, sidecar, after=None) -> int:
    """Run a simulation (streaming it with --connect), add the coil currents and the probe
    errors, and write the measurement file (--out) and recording (--rrd). A run that had to
    stop keeps and writes what it computed, and exits with status 3; a machine whose closed
    loop is unstable is not run (UnstableMachine, status 3)."""
    run_law = controller_options(machine, options)   # a machine whose loop is unstable is refused (exit 3)
    require_stable_over(machine, names, rpm, rpm_end, run_law.controller_hz if run_law.controller == "digital" else 0.0)
    stopped, res = None, None
    streamer = open_viewer(args)
    try:
        res = simulate(machine, names, rpm=rpm, duration=duration, rpm_end=rpm_end,
                       settle=args.settle, options=options, on_block=streamer)
    except SimulationError as e:
        stopped, res = e, e.result
    finally:
        if streamer is not None:
            streamer.close()
    res = add_sensor_errors(with_currents(res, machine, names), args.noise_um, args.offset_um, args.seed)
    said = after(res) if after is not None and res is not None and len(res) else None   # may add to the sidecar
    if res is not None and len(res) and args.out:
        if stopped is not None:
            sidecar["stopped"] = str(stopped)
        measurement.write(res, args.out, sidecar=sidecar)
        print(f"wrote {args.out}: {len(res)} samples, {res.duration:.3f} s at {options.fs:g} Hz")
    for event in res.events if res is not None else []:
        print(event.format())
    if getattr(args, "rrd", None) and res is not None and len(res):
        from twin.io import recording
        recording.save_simulation(res, args.rrd, machine)
        print(f"wrote {args.rrd}")
    if said:
        print(f"twin {command}: {said}", file=sys.stderr)
    return exit_status(command, stopped, streamer)


def open_viewer(args):
    """The viewer a run streams to (--connect), or None: checked before the run, so that no
    viewer is one line, not a lost run."""
    if not getattr(args, "connect", None):
        return None
    from twin.io import recording
    recording.check_viewer(args.connect)
    return recording.Streamer(args.connect)


def exit_status(command: str, stopped, streamer) -> int:
    """A run's exit, its outputs written: 3 when it had to stop (``stopped``, the
    SimulationError), 2 when its viewer failed, else 0; each said on stderr."""
    if stopped is not None:
        print(f"twin {command}: stopped: {stopped}", file=sys.stderr)
        return 3
    if streamer is not None and streamer.error:
        print(f"twin {command}: {streamer.error}; the outputs were written", file=sys.stderr)
        return 2
    return 0


def check_run_opts(args) -> None:
    """The options every run has: none below zero (settling, noise, offsets), a rate above."""
    for name, v in (("--settle", args.settle), ("--noise-um", args.noise_um), ("--offset-um", args.offset_um)):
        if not v >= 0:
            raise UsageError(f"{name} must be zero or more, not {v:g}")
    if not args.fs > 0:
        raise UsageError(f"--fs must be above zero, not {args.fs:g}")


def speed_limit_rpm(machine, names) -> float:
    """The highest speed a run may ask of the machine, rpm: 10% past the larger of its slip
    table's last speed and its highest rotor mode at standstill (beyond both the machine
    file describes nothing: no measured slip, no modes it was made for)."""
    from twin.effects import build_effects
    from twin.linear.model import LinearModel

    top = max(machine["slip"]["speed_rpm"])
    modes = LinearModel(machine, build_effects(machine, names), 0.0).rotor_modes()
    highest = max((m.freq_hz * 60 for m in modes), default=0.0)
    return 1.1 * max(top, highest)


def check_speeds(machine, names, **speeds) -> None:
    """Each speed (option name -> rpm) above zero and within speed_limit_rpm."""
    for opt, rpm in speeds.items():
        if rpm is not None and not rpm > 0:
            raise UsageError(f"--{opt.replace('_', '-')} must be above zero, not {rpm:g}")
    top = max(machine["slip"]["speed_rpm"])
    asked = {k: v for k, v in speeds.items() if v is not None and v > top}
    if asked:
        limit = speed_limit_rpm(machine, names)
        for opt, rpm in asked.items():
            if rpm > limit:
                raise UsageError(f"--{opt.replace('_', '-')} {rpm:g}: beyond what the machine describes (its slip "
                                 f"table ends at {top:g} rpm, and no rotor mode lies that high); allowed up to "
                                 f"{limit:.0f} rpm")


def plugin_origins(names) -> dict[str, str]:
    """The plug-in each of the named effects came from (for a sidecar: what to load)."""
    return {n: origin(n) for n in names if origin(n)}


def effect_values(machine, names) -> dict[str, dict]:
    """Every parameter of the always-on and the named effects, defaults filled in."""
    out = {"amb": {}, "unbalance": dict(machine.effects.get("unbalance", {}))}
    for n in names:
        values = {k: v.default for k, v in lookup(n).params.items()}
        values.update(machine.effects.get(n, {}))
        out[n] = values
    return out
