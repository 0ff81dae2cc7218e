"""The linear model: modes and critical speeds against docs/physics.md."""
import numpy as np
import pytest

from twin.effects import build_effects
from twin.linear.model import LinearModel, critical_speeds


def test_standstill_rigid_body_modes(machine):
    # docs/physics.md: cylindrical near 2000 rpm (zeta 0.12), conical 3033 rpm (zeta 0.18)
    modes = LinearModel(machine, build_effects(machine, []), 0.0).rotor_modes()
    assert len(modes) == 4
    cyl, con = modes[0], modes[2]
    assert cyl.freq_hz * 60 == pytest.approx(2000, rel=0.01)
    assert cyl.zeta == pytest.approx(0.12, abs=0.005)
    assert con.freq_hz * 60 == pytest.approx(3033, rel=0.005)
    assert con.zeta == pytest.approx(0.18, abs=0.005)


def test_gyroscopic_split_of_the_conical_pair(machine):
    # docs/physics.md: about +-20 rpm at 3000 rpm
    modes = LinearModel(machine, build_effects(machine, []), 3000 * np.pi / 30).rotor_modes()
    bw, fw = modes[2], modes[3]
    assert (bw.whirl, fw.whirl) == ("backward", "forward")
    half_split = (fw.freq_hz - bw.freq_hz) * 60 / 2
    assert 15 < half_split < 30


def test_forward_critical_speeds(machine):
    cs = critical_speeds(machine, build_effects(machine, []))
    rpm = [c["rpm"] for c in cs]
    assert rpm[0] == pytest.approx(2000, rel=0.01)
    assert rpm[1] == pytest.approx(3056, rel=0.01)


def test_anisotropy_splits_x_and_y(machine):
    m = machine.with_effects({"anisotropy": {"delta1": 0.1, "delta2": 0.1}})
    modes = LinearModel(m, build_effects(m, ["anisotropy"]), 0.0).rotor_modes()
    # stiffness ~ gain: x softer (1 - delta), y stiffer (1 + delta)
    assert modes[1].freq_hz - modes[0].freq_hz > 2.0


def test_a_pull_of_another_field_angle_shares_the_matrices(machine):
    """Models that differ only in a pull's field angle share their matrices (model_key without
    inputs, LinearModel.with_inputs), and the steady state of the shared one is that of a
    model built anew: the angle only turns the lines the pull couples."""
    from twin.linear.harmonic import SteadyStates
    from twin.linear.model import model_key

    def effects(angle):
        return build_effects(machine.with_effects({"ump": {"scale": 1.4, "field_angle": angle}}), ["ump"])

    first, second = effects(0.3), effects(1.1)
    assert model_key(machine, first, inputs=False) == model_key(machine, second, inputs=False)
    assert model_key(machine, first) != model_key(machine, second)
    omegas, slips = np.array([180.0, 220.0, 300.0]), np.array([0.4, 0.6, 0.9])
    shared = LinearModel(machine, first, 220.0, 0.6)
    SteadyStates(shared, omegas, slips, np.full(3, -10.0))
    turned = SteadyStates(shared.with_inputs(second), omegas, slips, np.full(3, -10.0))
    anew = SteadyStates(LinearModel(machine, second, 220.0, 0.6), omegas, slips, np.full(3, -10.0))
    assert np.max(np.abs(turned.Y - anew.Y)) <= 1e-12 * np.max(np.abs(anew.Y))
    assert np.max(np.abs(turned.Y - SteadyStates(shared, omegas, slips, np.full(3, -10.0)).Y)) > 1e-3 * np.max(
        np.abs(anew.Y))
