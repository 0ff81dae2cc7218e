"""Running the twin from a command: simulate, stream, add probe errors, write the outputs."""
from __future__ import annotations

import sys

from twin.analysis import measurement
from twin.core.catalogue import lookup, origin
from twin.linear.stability import require_stable_over
from twin.sim.currents import with_currents
from twin.sim.engine import SimulationError, controller_options, simulate
from twin.sim.sensors import add_sensor_errors


def run_to_outputs(args, machine, names, command, *, rpm, rpm_end, duration, options, sidecar) -> int:
    """Run a simulation (streaming it with --connect), add the coil currents and the probe
    errors, and write the measurement file (--out) and recording (--rrd). A run that had to
    stop keeps and writes what it computed, and exits with status 3; a machine whose closed
    loop is unstable is not run (UnstableMachine, status 3)."""
    run_law = controller_options(machine, options)   # a machine whose loop is unstable is refused (exit 3)
    require_stable_over(machine, names, rpm, rpm_end, run_law.controller_hz if run_law.controller == "digital" else 0.0)
    stopped, res = None, None
    streamer = None
    if getattr(args, "connect", None):
        from twin.io import recording
        streamer = recording.Streamer(args.connect)
    try:
        res = simulate(machine, names, rpm=rpm, duration=duration, rpm_end=rpm_end,
                       settle=args.settle, options=options, on_block=streamer)
    except SimulationError as e:
        stopped, res = e, e.result
    finally:
        if streamer is not None:
            streamer.close()
    res = add_sensor_errors(with_currents(res, machine, names), args.noise_um, args.offset_um, args.seed)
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
    if stopped is not None:
        print(f"twin {command}: stopped: {stopped}", file=sys.stderr)
        return 3
    return 0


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
