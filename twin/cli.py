"""The ``twin`` command line. Units at the edges: rpm, Hz, s, um where the option says so."""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from twin.machine import Machine, MachineError


class UsageError(ValueError):
    pass


def _effect_list(text: str | None) -> list[str]:
    from twin.effects import REGISTRY

    names = [n.strip() for n in (text or "").split(",") if n.strip()]
    for n in names:
        if n not in REGISTRY:
            raise UsageError(f"unknown effect {n!r}; valid effects: {', '.join(sorted(REGISTRY))}")
    return names


def _parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        raise UsageError(f"--set value {text!r} is not a number or a list") from None


def machine_from_args(args, effects: list[str] | None = None) -> tuple[Machine, list[str]]:
    """The machine of --machine, with the effects of --effects switched on and --set applied.

    ``--set effect.param=value`` sets an effect parameter; ``--set section.key=value`` a
    machine value. Effects already in the machine file stay on."""
    machine = Machine.load(getattr(args, "machine", None))
    names = list(dict.fromkeys([*machine.effects, *(effects or [])]))
    eff = {n: dict(machine.effects.get(n, {})) for n in names if n not in ("amb", "unbalance")}
    raw = {k: dict(v) for k, v in machine.data.items() if k != "effects"}
    for item in getattr(args, "set", None) or []:
        key, sep, val = item.partition("=")
        head, dot, param = key.strip().partition(".")
        if not sep or not dot or not param:
            raise UsageError(f"--set {item!r}: expected NAME.KEY=VALUE, such as ump.scale=1.3")
        v = _parse_value(val)
        from twin.effects import REGISTRY
        if head in REGISTRY:
            if head in ("amb", "unbalance"):
                eff.setdefault(head, {})[param] = v
            elif head not in eff:
                raise UsageError(f"--set {item!r}: effect {head!r} is not on; add it with --effects")
            else:
                eff[head][param] = v
        elif head in raw:
            if param not in raw[head]:
                raise UsageError(f"--set {item!r}: unknown key {head}.{param}; valid keys: {', '.join(raw[head])}")
            raw[head][param] = v
        else:
            raise UsageError(f"--set {item!r}: {head!r} is neither an effect nor a machine section")
    raw["effects"] = eff
    return Machine(raw, machine.source), [n for n in names if n not in ("amb", "unbalance")]


# commands ----------------------------------------------------------------------------
def cmd_simulate(args) -> int:
    from twin.engine import Options

    from twin.commands import _refuse_overwrite
    _refuse_overwrite(args.out, args.machine)
    _refuse_overwrite(args.rrd, args.machine, args.out)
    machine, names = machine_from_args(args, _effect_list(args.effects))
    if args.duration <= 0 or args.fs <= 0 or args.rpm <= 0:
        raise UsageError("--rpm, --duration and --fs must be above zero")
    opts = Options(fs=args.fs, controller=args.controller, controller_hz=args.controller_hz, dt=args.dt)
    desc = describe_run(args, machine, names)
    return run_to_outputs(args, machine, names, "simulate", rpm=args.rpm, rpm_end=args.rpm_end,
                          duration=args.duration, options=opts, sidecar=desc)


def run_to_outputs(args, machine, names, command, *, rpm, rpm_end, duration, options, sidecar) -> int:
    """Run a simulation (streaming it with --connect), add the probe errors, and write the
    measurement file (--out) and recording (--rrd). A run that had to stop keeps and
    writes what it computed, and exits with status 3."""
    from twin import measurement
    from twin.engine import SimulationError, simulate

    stopped = None
    streamer = None
    if getattr(args, "connect", None):
        from twin import recording
        streamer = recording.Streamer(args.connect)
    try:
        res = simulate(machine, names, rpm=rpm, duration=duration, rpm_end=rpm_end,
                       settle=args.settle, options=options, on_block=streamer)
    except SimulationError as e:
        stopped, res = e, e.result
    finally:
        if streamer is not None:
            streamer.close()
    res = add_sensor_errors(res, args.noise_um, args.offset_um, args.seed)
    if res is not None and len(res) and args.out:
        if stopped is not None:
            sidecar["stopped"] = str(stopped)
        measurement.write(res, args.out, sidecar=sidecar)
        print(f"wrote {args.out}: {len(res)} samples, {res.duration:.3f} s at {options.fs:g} Hz")
    for ev in res.events if res is not None else []:
        print(f"event: {ev['event']} at t = {ev['time_s']:.4f} s, bearing {ev['bearing']}, "
              f"{ev['angle_deg']:.0f} deg, radius {ev['radius_m'] * 1e6:.0f} um")
    if getattr(args, "rrd", None) and res is not None and len(res):
        from twin import recording
        recording.save_simulation(res, args.rrd, machine)
        print(f"wrote {args.rrd}")
    if stopped is not None:
        print(f"twin {command}: stopped: {stopped}", file=sys.stderr)
        return 3
    return 0


def add_sensor_errors(res, noise_um: float, offset_um: float, seed: int):
    """Probe noise (white, RMS noise_um) and a constant offset per channel (uniform in
    +-offset_um), drawn from one generator seeded with ``seed``."""
    if res is None or (noise_um <= 0 and offset_um <= 0):
        return res
    rng = np.random.default_rng(seed)
    ch = {}
    for c in ("x1", "y1", "x2", "y2"):
        off = rng.uniform(-offset_um, offset_um) * 1e-6 if offset_um > 0 else 0.0
        ch[c] = res[c] + off + (rng.normal(0.0, noise_um * 1e-6, len(res)) if noise_um > 0 else 0.0)
    out = res.with_channels(**ch)
    out.meta.update({"noise_um_rms": noise_um, "offset_um_max": offset_um, "seed": seed})
    return out


def describe_run(args, machine, names) -> dict:
    eff = {"amb": {}, "unbalance": dict(machine.effects.get("unbalance", {}))}
    for n in names:
        from twin.effects import lookup
        p = {k: v.default for k, v in lookup(n).params.items()}
        p.update(machine.effects.get(n, {}))
        eff[n] = p
    speed = f"{args.rpm:g} rpm" if args.rpm_end is None else f"a ramp {args.rpm:g} -> {args.rpm_end:g} rpm"
    return {"description": f"twin simulate: {speed}, {args.duration:g} s at {args.fs:g} Hz, "
                           f"effects {', '.join(eff)}; sensor noise {args.noise_um:g} um RMS.",
            "speed_rpm": args.rpm, "speed_rpm_end": args.rpm_end, "sampling_hz": args.fs,
            "machine": machine.source, "effects": eff, "noise_um_rms": args.noise_um,
            "offset_um_max": args.offset_um, "seed": args.seed, "settle_s": args.settle}


def cmd_modes(args) -> int:
    from twin.effects import build_effects
    from twin.linear import LinearModel, critical_speeds

    machine, names = machine_from_args(args, _effect_list(args.effects))
    eff = build_effects(machine, names)
    lm = LinearModel(machine, eff, args.rpm * np.pi / 30)
    print(f"rotor modes at {args.rpm:g} rpm ({', '.join(eff)}):")
    print("  frequency      rpm  damping  whirl")
    for md in lm.rotor_modes():
        print(f"  {md.freq_hz:7.2f} Hz {md.freq_hz * 60:8.1f}  {md.zeta:7.3f}  {md.whirl}")
    cs = critical_speeds(machine, eff)
    print("damped critical speeds (rpm): " + ", ".join(f"{c['rpm']:.0f} ({c['whirl']})" for c in cs))
    return 0


def run_output_opts(sp, settle: float):
    """Options of the commands that run the twin and write what it measured."""
    sp.add_argument("--settle", type=float, default=settle, help=f"settling time before recording, s (default {settle:g})")
    sp.add_argument("--noise-um", type=float, default=0.0, help="probe noise, um RMS")
    sp.add_argument("--offset-um", type=float, default=0.0, help="probe offsets, up to +- this many um")
    sp.add_argument("--seed", type=int, default=0, help="seed of the noise and offsets")
    sp.add_argument("--out", metavar="FILE", help="measurement file to write (.csv or .csv.gz)")
    sp.add_argument("--rrd", metavar="PATH", help="also save a Rerun recording")
    sp.add_argument("--connect", nargs="?", const="rerun+http://127.0.0.1:9876/proxy", metavar="URL",
                    help="stream to a running Rerun viewer while running (default: the local viewer)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="twin", description="Digital twin of an AMB spindle with an induction motor.")
    sub = p.add_subparsers(dest="command", required=True)

    def machine_opts(sp, effects=True):
        sp.add_argument("--machine", metavar="FILE", help="machine file (TOML); default: the reference machine")
        if effects:
            sp.add_argument("--effects", metavar="A,B", default="", help="effects to switch on, comma-separated")
        sp.add_argument("--set", action="append", metavar="NAME.KEY=VALUE",
                        help="set an effect parameter (ump.scale=1.3) or a machine value (rotor.mass=6.2)")

    s = sub.add_parser("simulate", help="simulate the spindle and write a measurement file")
    machine_opts(s)
    s.add_argument("--rpm", type=float, required=True, help="shaft speed, rpm (start speed of a ramp)")
    s.add_argument("--rpm-end", type=float, help="end speed of a linear ramp, rpm")
    s.add_argument("--duration", type=float, default=4.0, help="recorded time, s (default 4)")
    s.add_argument("--fs", type=float, default=5000.0, help="sampling rate, Hz (default 5000)")
    s.add_argument("--controller", choices=("continuous", "digital"), default="continuous")
    s.add_argument("--controller-hz", type=float, default=20000.0, help="digital controller rate, Hz (>= 10000)")
    s.add_argument("--dt", type=float, default=1e-4, help="largest integration step, s")
    run_output_opts(s, settle=3.0)
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("modes", help="linear model: rotor modes and damped critical speeds")
    machine_opts(s)
    s.add_argument("--rpm", type=float, default=0.0, help="spin speed of the mode table, rpm")
    s.set_defaults(func=cmd_modes)

    from twin import commands
    commands.add_subcommands(sub, machine_opts)
    return p


def main(argv=None) -> int:
    from twin.diagnose import RecordTooShort
    from twin.measurement import MeasurementError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (UsageError, MachineError, MeasurementError, RecordTooShort) as e:
        print(f"twin {args.command}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"twin {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:   # output piped into head, say
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
