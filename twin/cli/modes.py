"""twin modes: the linear model's rotor modes (shapes, equivalent bearings) and damped critical speeds."""
from __future__ import annotations

import numpy as np

from twin.cli.options import machine_from_args, machine_opts, report_opts
from twin.io.output import refuse_overwrite, write_json
from twin.linear.model import critical_speeds
from twin.linear.shapes import mode_shapes
from twin.linear.stability import loop_model, require_stable

NAME = "modes"


def add_parser(sub) -> None:
    s = sub.add_parser(NAME, help="linear model: rotor modes, their shapes and equivalent bearings, critical speeds",
                       description="The linear model's rotor modes: frequency, damping, whirl, shape (cylindrical or "
                                   "conical, with the ratio of the sensor planes' amplitudes) and each bearing's "
                                   "equivalent stiffness and damping at the mode's frequency (from the controller's "
                                   "frequency response); the derived k_s, k_i, k_m; the damped critical speeds. Exit "
                                   "status 3 when the closed loop is unstable.")
    machine_opts(s)
    s.add_argument("--rpm", type=float, default=0.0, help="spin speed of the mode table, rpm")
    report_opts(s, "the modes")
    s.set_defaults(func=run)


CROSS_SHARE = 0.01      # a bearing is cross-coupled when an off-diagonal term passes this share of the diagonal


def is_coupled(bearing) -> bool:
    """Whether the bearing's 2x2 dynamic stiffness has cross terms (CROSS_SHARE of its diagonal)."""
    K = bearing.matrix
    return K is not None and float(np.max(np.abs([K[0, 1], K[1, 0]]))) > CROSS_SHARE * float(np.max(np.abs(np.diag(K))))


def cross_coupling(freq_hz: float, j: int, bearing) -> str:
    """One line: the bearing's stiffness (kN/m) and damping (N s/m) matrices at the mode."""
    k, c = bearing.stiffness_matrix / 1e3, bearing.damping_matrix

    def pair(a):
        return f"[[{a[0, 0]:.1f}, {a[0, 1]:.1f}], [{a[1, 0]:.1f}, {a[1, 1]:.1f}]]"

    return f"    {freq_hz:7.2f} Hz, bearing {j}: K {pair(k)} kN/m, C {pair(c)} N s/m"


def run(args) -> int:
    refuse_overwrite(args.json, args.machine)
    machine, names = machine_from_args(args)
    model = loop_model(machine, names, args.rpm)
    require_stable(model, f"at {args.rpm:g} rpm: ")
    effects = model.effects
    shapes = mode_shapes(model)
    speeds = critical_speeds(machine, effects)
    print(f"rotor modes at {args.rpm:g} rpm ({', '.join(effects)}):")
    if machine.controller_hz:
        print(f"  digital controller at {machine.controller_hz:g} Hz: the sampled loop's modes")
    print("  frequency      rpm  damping  whirl     shape        plane 2/1   bearing 1: k kN/m  c N s/m"
          "   bearing 2: k kN/m  c N s/m")
    coupled = []
    for m in shapes:
        (b1, b2) = m.bearings
        print(f"  {m.freq_hz:7.2f} Hz {m.freq_hz * 60:8.1f}  {m.zeta:7.3f}  {m.whirl:<8}  {m.shape:<11}  "
              f"{m.plane_ratio:+9.3f}   {b1.stiffness_n_m / 1e3:17.1f}  {b1.damping_n_s_m:7.1f}"
              f"   {b2.stiffness_n_m / 1e3:17.1f}  {b2.damping_n_s_m:7.1f}")
        coupled += [cross_coupling(m.freq_hz, j, b) for j, b in enumerate(m.bearings, start=1) if is_coupled(b)]
    print("  (plane 2/1: the mode's amplitude at the sensor planes; equivalent bearing: the force at the actuator "
          "over its displacement for the mode's shape at its frequency, the probes' offset included)")
    if coupled:
        print("  cross-coupled bearings (probes and coils apart, or per-axis gains): the k and c above are what the "
              "mode's whirl feels; the 2x2 matrices, machine frame:")
        for line in coupled:
            print(line)
    print(f"derived: k_s = {machine.k_s:.0f} N/m (the magnets' negative stiffness per axis), k_i = {machine.k_i:.2f} N/A, "
          f"k_m = {machine.k_m:.0f} N/m (the motor's pull, when ump is on)")
    print("damped critical speeds (rpm): " + ", ".join(f"{c['rpm']:.0f} ({c['whirl']})" for c in speeds))
    if args.json:
        write_json(args.json, {"rpm": args.rpm, "effects": list(effects), "controller_hz": machine.controller_hz or None,
                               "modes": [m.to_dict() for m in shapes],
                               "derived": {"k_s_n_m": machine.k_s, "k_i_n_a": machine.k_i, "k_m_n_m": machine.k_m},
                               "critical_speeds": speeds})
        print(f"wrote {args.json}")
    return 0
