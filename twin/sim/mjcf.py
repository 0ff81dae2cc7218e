"""MJCF of the spindle, generated from the machine file.

Named elements (Python looks them up by these names, never by index):
- body ``rotor`` with free joint ``rotor``; body ``stator`` (fixed).
- sites ``bearing1``, ``bearing2``, ``sensor1``, ``sensor2``, ``motor``,
  ``unbalance1``, ``unbalance2``, ``keyphasor`` (the reference mark, on +x at t = 0).
- geoms ``journal1``, ``journal2`` (rotor, at the backup bearings) and
  ``backup1_k``, ``backup2_k`` (stator ring segments): the touchdown contact pairs.
- actuators ``state_*``: zero-force integrators whose activations hold the
  controller states and the rotor angle, so that MuJoCo's RK4 integrates them in
  every stage (act' = ctrl, set by the engine's callback).

``mjcf/spindle.xml`` in the repository is this file for the reference machine.
"""
from __future__ import annotations

import math

SEGMENTS = 36                    # stator ring segments of each backup bearing
RING_THICKNESS = 2e-3            # m, radial
RING_HALF_WIDTH_AXIAL = 5e-3     # m
CONTACT_SOLREF = "0.0005 1"      # s, damping ratio: a stiff steel-on-steel touchdown
GRAVITY = (0.0, -9.81, 0.0)      # m/s^2, horizontal spindle, y up
TIMESTEP = 2e-4                  # s, the default (twin.sim.engine.Options.dt); the engine may change it
N_USERDATA = 32                  # userdata words: where the compiled callback finds its blocks


def state_actuators(effect_states: list[str]) -> list[str]:
    return [f"state_{n}" for n in effect_states]


def _num(v: float) -> str:
    """A number as MJCF takes it: 9 significant digits."""
    return f"{v:.9g}"


def generate(machine, state_names: list[str], backup_rings: bool = True) -> str:
    """The MJCF text for ``machine`` with one integrator actuator per internal state.

    ``backup_rings``: the segmented touchdown rings. Their geometry costs about a third of
    every step even with contact off, so the engine leaves them out of runs that do not
    study touchdown (those stop at the first contact, which needs no geometry)."""
    lines = [*_head(), '  <worldbody>', '    <body name="stator">', *_stator(machine)]
    if backup_rings:
        lines += _backup_rings(machine)
    lines += ['    </body>', '    <body name="rotor">', *_rotor(machine), *_rotor_sites(machine), '    </body>',
              '  </worldbody>', *_actuators(state_names), '</mujoco>']
    return "\n".join(lines) + "\n"


def _head() -> list[str]:
    """The model's name, compiler, size, options and defaults."""
    return [
        '<mujoco model="amb_spindle">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <size nuserdata="{N_USERDATA}"/>',
        f'  <option timestep="{_num(TIMESTEP)}" integrator="RK4" gravity="{" ".join(_num(x) for x in GRAVITY)}">',
        '    <flag contact="disable"/>',
        '  </option>',
        '  <visual><global offwidth="1280" offheight="720"/></visual>',
        '  <default>',
        '    <geom contype="0" conaffinity="0" rgba="0.6 0.6 0.65 1"/>',
        '    <general dyntype="integrator" gainprm="0" biastype="none" gear="0 0 0 0 0 0"/>',
        '  </default>',
    ]


def _stator(machine) -> list[str]:
    """The bearing and motor stators: translucent cylinders, for the picture only."""
    g, mo, R = machine["geometry"], machine["motor"], machine["rotor"]["radius"]
    parts = [("amb1_stator", g["bearing1_z"], R + machine["amb"]["gap"], 0.02),
             ("amb2_stator", g["bearing2_z"], R + machine["amb"]["gap"], 0.02),
             ("motor_stator", g["motor_z"], mo["stator_bore"] / 2, mo["length"] / 2)]
    return [f'      <geom name="{name}" type="cylinder" pos="0 0 {_num(z)}" '
            f'size="{_num(bore + 0.02)} {_num(half_length)}" rgba="0.3 0.35 0.5 0.25" group="2"/>'
            for name, z, bore, half_length in parts]


def _backup_rings(machine) -> list[str]:
    """The backup bearings' stator rings, SEGMENTS boxes each, their inner faces at the clearance."""
    g = machine["geometry"]
    r_inner = machine["rotor"]["radius"] + g["backup_clearance"]
    r_centre = r_inner + RING_THICKNESS / 2
    half_tangential = r_inner * math.tan(math.pi / SEGMENTS) * 1.05   # the segments overlap a little
    lines = []
    for j, z in ((1, g["bearing1_z"]), (2, g["bearing2_z"])):
        for k in range(SEGMENTS):
            phi = 2 * math.pi * k / SEGMENTS
            x, y = r_centre * math.cos(phi), r_centre * math.sin(phi)
            lines.append(
                f'      <geom name="backup{j}_{k}" type="box" pos="{_num(x)} {_num(y)} {_num(z)}" '
                f'euler="0 0 {_num(phi)}" size="{_num(RING_THICKNESS / 2)} {_num(half_tangential)} '
                f'{_num(RING_HALF_WIDTH_AXIAL)}" '
                f'contype="0" conaffinity="1" friction="0.1 0.005 0.0001" solref="{CONTACT_SOLREF}" '
                'rgba="0.8 0.5 0.2 1" group="3"/>')
    return lines


def _rotor(machine) -> list[str]:
    """The rotor's free joint, inertia, shaft, motor rotor and the journals at the backup bearings."""
    r, g, mo = machine["rotor"], machine["geometry"], machine["motor"]
    R, L = r["radius"], r["length"]
    return [
        '      <freejoint name="rotor"/>',
        f'      <inertial pos="0 0 0" mass="{_num(r["mass"])}" '
        f'diaginertia="{_num(r["J_transverse"])} {_num(r["J_transverse"])} {_num(r["J_polar"])}"/>',
        f'      <geom name="shaft" type="cylinder" size="{_num(R)} {_num(L / 2)}"/>',
        f'      <geom name="motor_rotor" type="cylinder" pos="0 0 {_num(g["motor_z"])}" '
        f'size="{_num(mo["rotor_diameter"] / 2)} {_num(mo["length"] / 2)}" rgba="0.7 0.4 0.2 1"/>',
        *(f'      <geom name="journal{j}" type="sphere" pos="0 0 {_num(g[f"bearing{j}_z"])}" size="{_num(R)}" '
          f'contype="1" conaffinity="0" friction="0.1 0.005 0.0001" solref="{CONTACT_SOLREF}" group="3"/>'
          for j in (1, 2)),
    ]


def _rotor_sites(machine) -> list[str]:
    """The named stations on the rotor (see the module's docstring)."""
    g, u, R = machine["geometry"], machine["unbalance"], machine["rotor"]["radius"]
    sites = [("bearing1", g["bearing1_z"], 0.0), ("bearing2", g["bearing2_z"], 0.0),
             ("sensor1", g["sensor1_z"], 0.0), ("sensor2", g["sensor2_z"], 0.0),
             ("motor", g["motor_z"], 0.0), ("unbalance1", u["plane1_z"], 0.0),
             ("unbalance2", u["plane2_z"], 0.0), ("keyphasor", g["sensor1_z"], R)]
    return [f'      <site name="{name}" pos="{_num(x)} 0 {_num(z)}" size="0.004"/>' for name, z, x in sites]


def _actuators(state_names: list[str]) -> list[str]:
    """One zero-force integrator per internal state (act' = ctrl, see the module's docstring)."""
    return ['  <actuator>', *(f'    <general name="{n}" joint="rotor"/>' for n in state_actuators(state_names)),
            '  </actuator>']
