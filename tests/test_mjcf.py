"""The MJCF model: generated from the machine file and checked against it."""
from pathlib import Path

import mujoco
import numpy as np
import pytest

from twin.sim.engine import Simulation

SHIPPED = Path(__file__).resolve().parents[1] / "mjcf" / "spindle.xml"


def test_shipped_mjcf_is_the_generated_one(machine):
    assert SHIPPED.read_text() == Simulation(machine, ["touchdown"]).xml, "run scripts/make_mjcf.py"


def test_compiled_model_carries_the_machine(machine):
    m = mujoco.MjModel.from_xml_path(str(SHIPPED))
    r, g, u = machine["rotor"], machine["geometry"], machine["unbalance"]
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "rotor")
    assert m.body_mass[b] == pytest.approx(r["mass"])
    np.testing.assert_allclose(m.body_inertia[b], [r["J_transverse"], r["J_transverse"], r["J_polar"]])
    want = {"bearing1": g["bearing1_z"], "bearing2": g["bearing2_z"], "sensor1": g["sensor1_z"],
            "sensor2": g["sensor2_z"], "motor": g["motor_z"], "unbalance1": u["plane1_z"],
            "unbalance2": u["plane2_z"]}
    for name, z in want.items():
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
        assert sid >= 0, name
        np.testing.assert_allclose(m.site_pos[sid], [0, 0, z], atol=1e-12)
    # backup ring: inner faces at rotor radius + clearance
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "journal1")
    assert m.geom_size[j][0] == pytest.approx(r["radius"])
    k = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "backup1_0")
    inner = np.linalg.norm(m.geom_pos[k][:2]) - m.geom_size[k][0]
    assert inner == pytest.approx(r["radius"] + g["backup_clearance"], rel=1e-9)


def test_changed_machine_changes_the_model(machine):
    d = {k: dict(v) for k, v in machine.data.items()}
    d["rotor"]["mass"] = 7.0
    from twin.core.machine import Machine
    sim = Simulation(Machine(d))
    assert sim.model.body_mass[sim.body] == pytest.approx(7.0)
