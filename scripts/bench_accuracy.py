"""Benchmark: wall time to simulate 3 s at 2000 rpm (the first critical speed) with the
1X within 1% of the linear model's continuous-law response. Goal: under 0.3 s.

Like the peer's AMB time response, the run starts with the rotor centred at speed and
the transient decays; the 1X is taken over the last second and compared, amplitude and
phase (|X - X_lin| / |X_lin|, worst of the four probes), with the harmonic solution of
the linear model. A bare ``mj_step`` of the same 3 s is timed beside it.

    python scripts/bench_accuracy.py
"""
import time

import mujoco
import numpy as np

from twin.analysis import signals as analysis
from twin.effects import build_effects
from twin.sim.engine import Options, Simulation
from twin.linear.harmonic import unbalance_response
from twin.core.machine import Machine
from twin.core.profile import SpeedProfile

RPM, SECONDS, GOAL_S = 2000.0, 3.0, 0.3


def run(machine, dt):
    sim = Simulation(machine, [], Options(progress=False, dt=dt, record_forces=False))
    prof = SpeedProfile.constant(machine, RPM, SECONDS)
    sim.run(SpeedProfile.constant(machine, RPM, 0.01), start="levitated")   # compile, if not yet
    t0 = time.perf_counter()
    res = sim.run(prof, start="levitated")
    wall = time.perf_counter() - t0
    last = res.t >= SECONDS - 1.0
    X = np.array([analysis.one_x(res[c][last], res["theta"][last]) for c in analysis.CHANNELS])
    ref = unbalance_response(machine, build_effects(machine, []), RPM)
    err = float(np.max(np.abs(X - ref) / np.abs(ref)))
    mujoco.mj_resetData(sim.model, sim.data)
    t0 = time.perf_counter()
    mujoco.mj_step(sim.model, sim.data, int(round(SECONDS / sim.model.opt.timestep)))
    bare = time.perf_counter() - t0
    return sim.model.opt.timestep, err, wall, bare


def main():
    machine = Machine.reference()
    print(f"{SECONDS:g} s of rotor time at {RPM:g} rpm, started centred; 1X over the last second "
          f"against the linear model")
    print(f"{'step':>10} {'1X error':>10} {'wall':>8} {'bare mj_step':>13}")
    rows = [run(machine, dt) for dt in (1e-4, 5e-5, 2.5e-5)]
    for dt, err, wall, bare in rows:
        print(f"{dt:10.2e} {100 * err:9.1e}% {wall:7.3f}s {bare:12.3f}s")
    dt, err, wall, bare = rows[0]
    print(f"largest step: dt = {dt:g} s, 1X error {100 * err:.1e}% (goal < 1%), {wall:.3f} s of wall time")
    print(f"twin / bare mj_step of the same 3 s = {wall / bare:.2f}")
    print(f"wall time / goal ({GOAL_S:g} s) = {wall / GOAL_S:.2f}   (goal <= 1, error < 1%)")


if __name__ == "__main__":
    main()
