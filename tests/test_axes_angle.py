"""Sensor and actuator axes at any angle (issue 15, item 6): geometry.sensor_angle_deg and
geometry.actuator_angle_deg per bearing. The readings are the probes' own (x at the sensor
angle from the machine's x axis, y 90 degrees further); each PID acts on its probe and
drives its coil pair along the actuator axes; unbalance, pull, gravity and the rotor
angle stay in the machine's frame.

Checked against the independent plant (tests/plant.py, its angle option written from the
same words), MuJoCo against the linear model with the sensors and actuators apart, the
rotational symmetry of an isotropic machine, and the diagnosis of a turned machine's
record with the right and with the 0 degree machine file."""
import math
import re
import warnings

import numpy as np
import pytest

import plant
from test_independent_plant import constant, nrmse
from twin.analysis import measurement
from twin.analysis.diagnosis import diagnose
from twin.core.errors import MachineError
from twin.core.machine import Machine
from twin.core.slip import slip_hz
from twin.core.units import RPM
from twin.effects import build_effects
from twin.linear.harmonic import SteadyState
from twin.linear.model import LinearModel
from twin.linear.stability import analyse
from twin.sim.engine import Options, simulate

PULL = {"ump": {"scale": 1.3, "field_angle": 1.0}}


def turned(sensor, actuator, effects=None, base=None) -> Machine:
    """The reference machine (or ``base``) with its axes at these angles (degrees; a number
    for both bearings or [bearing 1, bearing 2])."""
    m = base or Machine.reference()
    raw = {k: dict(v) for k, v in m.data.items()}
    raw["geometry"]["sensor_angle_deg"] = sensor
    raw["geometry"]["actuator_angle_deg"] = actuator
    raw["effects"] = effects or {}
    return Machine(raw)


def steady_readings(m, rpm, slip, t):
    return SteadyState(m, build_effects(m, list(m.effects)), rpm * RPM, slip).readings(t)


# --- the machine file ---------------------------------------------------------------------
def test_the_keys_default_to_the_machine_axes_and_leave_the_reference_as_it_is():
    m = Machine.reference()
    assert m.sensor_angles_deg == m.actuator_angles_deg == (0.0, 0.0)
    assert "sensor_angle_deg" not in m["geometry"] and "actuator_angle_deg" not in m["geometry"]
    t = turned(45, [30, -20.5])
    assert t.sensor_angles_deg == (45.0, 45.0) and t.actuator_angles_deg == (30.0, -20.5)
    again = Machine(__import__("tomllib").loads(t.to_toml()))
    assert again.sensor_angles_deg == (45.0, 45.0) and again.actuator_angles_deg == (30.0, -20.5)


@pytest.mark.parametrize("value,words", [
    ("45", "expected a number or two numbers [bearing 1, bearing 2]"),
    ([1, 2, 3], "expected a number or two numbers"),
    (400, "geometry.sensor_angle_deg = 400: out of range, allowed [-360, 360]"),
])
def test_a_bad_angle_is_refused_by_name(value, words):
    with pytest.raises(MachineError, match=re.escape(words)):
        turned(value, 0)


# --- the linear model against the independent plant and MuJoCo -----------------------------
@pytest.mark.parametrize("sensor,actuator", [((45, 45), (45, 45)), ((30, -20), (35, -14))])
def test_the_steady_state_at_an_angle_matches_the_independent_plant(sensor, actuator):
    """The plant's readings along its probes, its coils along their own axes, with the pull:
    the same agreement as at 0 degrees (tests/test_independent_plant.py)."""
    rpm, fs = 2304.0, 5000.0
    m = turned(list(sensor), list(actuator), PULL)
    f_slip = plant.slip_at(rpm)
    readings = plant.record(fs, 1.0, *constant(rpm), settle=4.0, k_pull=1.3 * plant.K_M, field_angle=1.0,
                            slip_hz=f_slip, sensor_deg=sensor, actuator_deg=actuator)
    assert nrmse(readings, steady_readings(m, rpm, f_slip, np.arange(readings.shape[1]) / fs)) < 1e-4


def test_mujoco_with_sensors_and_actuators_apart_matches_the_linear_steady_state():
    """A 30 degree machine whose coils sit 5 degrees further (the loops couple): MuJoCo's
    1X against the harmonic steady state's, per probe."""
    rpm = 2000.0
    m = turned(30, 35)
    res = simulate(m, [], rpm=rpm, duration=1.0, settle=1.0, options=Options(progress=False))
    r = res.displacements()
    model = steady_readings(m, rpm, slip_hz(m, rpm), res.t)
    e = np.exp(-1j * rpm * RPM * res.t)
    one_x = lambda a: 2 * (a - a.mean(axis=1, keepdims=True)) @ e / len(e)
    sim_1x, lin_1x = one_x(r), one_x(model)
    assert np.all(np.abs(sim_1x - lin_1x) < 0.01 * np.abs(lin_1x))
    assert nrmse(r, model) < 1e-5
    # and it is not the aligned machine's response turned: the coupling is there
    aligned = steady_readings(turned(30, 30), rpm, slip_hz(m, rpm), res.t)
    assert nrmse(r, aligned) > 0.05


def test_a_turned_isotropic_machine_is_the_aligned_one_seen_along_its_probes():
    """Rotational symmetry: sensors and actuators both at 45 degrees read the 0 degree
    machine's motion along the turned probes, and the same motion is the 0 degree machine's
    with its balance state and the pull's field angle turned back by 45 degrees; a record
    of an isotropic machine alone cannot tell its axes' angle, the machine file must."""
    rpm, a = 2304.0, math.pi / 4
    t = np.arange(2000) / 5000.0
    slip = plant.slip_at(rpm)
    r45 = steady_readings(turned(45, 45, PULL), rpm, slip, t)
    r0 = steady_readings(turned(0, 0, PULL), rpm, slip, t)
    c, s = math.cos(a), math.sin(a)
    along = np.vstack([c * r0[0] + s * r0[1], c * r0[1] - s * r0[0], c * r0[2] + s * r0[3], c * r0[3] - s * r0[2]])
    assert np.max(np.abs(along - r45)) < 1e-12 * np.max(np.abs(r45))
    ref = Machine.reference()
    back = {"ump": {"scale": 1.3, "field_angle": 1.0 - a}, "unbalance": {}}
    for j in (1, 2):
        u = complex(*ref["unbalance"][f"plane{j}_g_mm"]) * complex(c, -s)
        back["unbalance"].update({f"plane{j}_x_gmm": u.real, f"plane{j}_y_gmm": u.imag})
    r_back = steady_readings(turned(0, 0, back), rpm, slip, t)
    assert np.max(np.abs(r_back - r45)) < 1e-9 * np.max(np.abs(r45))


# --- stability ------------------------------------------------------------------------------
def test_a_turned_isotropic_machine_has_the_aligned_sensitivity_and_apart_the_loops_couple():
    """Turning an isotropic machine changes nothing: the sensitivity peaks of a 45/45 degree
    machine are the 0 degree ones on every axis, at 0 and 6000 rpm. Coils 10 degrees off
    their probes turn each loop's gain by 10 degrees: the peak rises, and at 12 degrees the
    33 Hz modes' phase margin is gone (unstable)."""
    names = []
    for rpm in (0.0, 6000.0):
        ref = analyse(LinearModel(turned(0, 0), build_effects(turned(0, 0), names), rpm * RPM), rpm)
        t45 = analyse(LinearModel(turned(45, 45), build_effects(turned(45, 45), names), rpm * RPM), rpm)
        assert t45.stable
        for axis, margins in ref.axes.items():
            assert t45.axes[axis].sensitivity_peak == pytest.approx(margins.sensitivity_peak, rel=1e-9)
            assert t45.axes[axis].peak_hz == pytest.approx(margins.peak_hz, rel=1e-6)
        assert ref.axes["b1x"].sensitivity_peak == pytest.approx(2.89, abs=0.02)   # issue 15's figure
    off = turned(30, 40)
    apart = analyse(LinearModel(off, build_effects(off, names), 0.0), 0.0)
    assert apart.stable and apart.axes["b1x"].sensitivity_peak > 1.2 * ref.axes["b1x"].sensitivity_peak
    too_far = turned(30, 42)
    gone = analyse(LinearModel(too_far, build_effects(too_far, names), 0.0), 0.0)
    assert not gone.stable and re.search(r"at 3[34]\.\d+ Hz", gone.unstable_mode)


# --- the kernel -----------------------------------------------------------------------------
def test_a_controller_law_that_does_not_say_its_frame_is_warned_about_when_the_coils_turn():
    from twin.effects import Effect, register, unregister
    from twin.sim.engine import Simulation

    def nudge_law(x, p, f, dx):
        f[0, 0], f[0, 1] = p[0], 0.0

    @register
    class Nudge(Effect):
        name = "nudge_test"
        requires = ("amb",)
        planes = ("bearing1",)
        law = staticmethod(nudge_law)

        def law_params(self, at):
            return [self.machine["geometry"]["bearing1_z"]]

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            quick = Options(progress=False, compiled=False)   # the kernel's set-up only: nothing to compile
            Simulation(turned(0, 0), ["nudge_test"], quick).kernel
            assert not [w for w in caught if "nudge_test" in str(w.message)]
            Simulation(turned(45, 45), ["nudge_test"], quick).kernel
        said = [str(w.message) for w in caught if "nudge_test" in str(w.message)]
        assert len(said) == 1 and "Effect.actuator_frame" in said[0]
    finally:
        unregister("nudge_test")


# --- the diagnosis --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def turned_record(tmp_path_factory):
    """1 s of the plant at 2000 rpm (near the cylindrical mode), sensors and coils at 45
    degrees, the pull at 1.3 k_m with a 1 Hz slip (one beat period), 0.3 um probe noise."""
    rpm, fs, slip = 2000.0, 5000.0, 1.0
    w = rpm * RPM
    readings = plant.record(fs, 1.0, *constant(rpm), settle=3.0, k_pull=1.3 * plant.K_M, field_angle=1.0, slip_hz=slip,
                            sensor_deg=(45, 45), actuator_deg=(45, 45))
    readings = readings + 0.3e-6 * np.random.default_rng(1).standard_normal(readings.shape)
    n = readings.shape[1]
    t = np.arange(n) / fs
    path = tmp_path_factory.mktemp("axes") / "turned45.csv"
    plant.write_csv(path, t, readings, np.full(n, rpm), np.full(n, slip), plant.keyphasor(w * t))
    return path


def test_a_turned_machine_is_diagnosed_with_its_own_machine_file(turned_record):
    m = turned(45, 45)
    d = diagnose(measurement.read(turned_record, m), m, [])
    assert d.verdict == ["ump"]
    assert d.fitted["ump"]["scale"] == pytest.approx(1.3, rel=0.03)
    assert d.fitted["ump"]["field_angle"] == pytest.approx(1.0, abs=0.03)
    assert d.nrmse_after < 1.6 * d.noise_floor_nrmse


def test_with_the_0_degree_machine_file_the_pull_does_not_fit(turned_record):
    """Read with the 0 degree machine the probes' turn looks like a balance state turned by
    -45 degrees: the pull alone stays far from the record (and from its true strength), so
    it is not what explains the record; the 0 degree machine reaches the floor only with the
    balance state turned and the pull, [unbalance, ump]: the rotational symmetry above. Only
    the machine file can say the axes' angle."""
    m = Machine.reference()
    d = diagnose(measurement.read(turned_record, m), m, [], max_effects=2)    # a third round finds nothing
    pull = next(c for c in d.candidates if c.effect == "ump")
    assert pull.nrmse > 20 * d.noise_floor_nrmse
    assert not 0.8 < pull.params["scale"] / 1.3 < 1.25
    assert sorted(d.verdict) == ["ump", "unbalance"] and d.nrmse_after < 1.6 * d.noise_floor_nrmse
    assert d.nrmse > 4 * diagnose_nrmse_of_turned(turned_record)


def diagnose_nrmse_of_turned(path):
    """The plain model's NRMSE on the record with the right (45 degree) machine."""
    from twin.analysis.compare import compare
    m = turned(45, 45)
    return compare(measurement.read(path, m), m, []).nrmse
