"""A digital controller (the machine file's controller.sample_rate_hz): the harmonic steady
state and the modes of the sampled loop, held against MuJoCo running the controller as
twin.sim.kernel's ``_tick`` does (Tustin's rule on I and w, zero-order hold of the current)."""
import json

import numpy as np
import pytest

from twin.analysis import measurement
from twin.analysis.diagnosis import diagnose
from twin.analysis.signals import nrmse
from twin.cli.main import main
from twin.core.machine import Machine
from twin.core.units import RPM
from twin.effects import build_effects
from twin.linear.harmonic import SteadyState
from twin.linear.model import LinearModel, critical_speeds
from twin.sim.engine import DEFAULT_CONTROLLER_HZ, Options, controller_options, simulate

ALL = {"ump": {"scale": 1.3, "field_angle": 1.0}, "ump_eddy": {"tau": 1.0},
       "anisotropy": {"delta1": 0.08, "delta2": -0.05}, "runout": {"a11": 2e-6, "psi11": 0.3, "a12": 1e-6, "a23": 5e-7}}
CASES = {   # name: (rpm, effects, controller rate Hz)
    "2000rpm": (2000.0, {}, 20000.0),                       # the cylindrical critical speed
    "2304rpm_ump": (2304.0, {"ump": {"scale": 1.3, "field_angle": 1.0}}, 20000.0),
    "2000rpm_40kHz": (2000.0, {}, 40000.0),
    "2210rpm_all": (2210.0, ALL, 20000.0),                  # gain factors and readings through the hold too
}


def digital(machine: Machine, hz: float) -> Machine:
    """The machine with a digital controller at hz."""
    d = {k: dict(v) for k, v in machine.data.items()}
    d["controller"]["sample_rate_hz"] = hz
    return Machine(d, machine.source)


def steady(machine, names, rpm, slip):
    return SteadyState(machine, build_effects(machine, names), rpm * RPM, slip)


@pytest.fixture(scope="module", params=sorted(CASES))
def digital_run(request):
    """A MuJoCo run with the digital controller. Its machine file says continuous, so the run
    starts in the continuous law's steady state, 3% off the sampled one, and has to find
    the sampled loop's own during the settling."""
    rpm, eff, hz = CASES[request.param]
    m = Machine.reference().with_effects(eff)
    res = simulate(m, list(eff), rpm=rpm, duration=1.0, settle=0.5,
                   options=Options(progress=False, controller="digital", controller_hz=hz))
    assert res.meta["controller"] == "digital"
    return m, list(eff), rpm, hz, res


def test_harmonic_steady_state_of_the_digital_controller_is_the_mujoco_run(digital_run):
    m, names, rpm, hz, res = digital_run
    slip = float(res["slip_hz"][0])
    err_digital = nrmse(res.displacements(), steady(digital(m, hz), names, rpm, slip).readings(res.t))
    err_continuous = nrmse(res.displacements(), steady(m, names, rpm, slip).readings(res.t))
    # the issue asks for 1e-3; measured 1.6e-7 (40 kHz) to 3.4e-7 (MuJoCo's RK4, and the
    # slow integrator modes the start off the sampled steady state leaves), against
    # 1.4e-2 (40 kHz) to 2.8e-2 for the continuous law
    assert err_digital < 1e-5
    assert err_continuous > 1e3 * err_digital


def test_the_sampled_loop_converges_to_the_continuous_law_first_order_in_T():
    m = Machine.reference()
    ref = steady(m, [], 2000, 0.0)
    dev = {hz: np.abs(steady(digital(m, hz), [], 2000, 0.0).Y - ref.Y).max() / np.abs(ref.Y).max()
           for hz in (20000.0, 40000.0, 1e8)}
    assert 0.02 < dev[20000.0] < 0.04                        # the hold's T/2 delay near the critical
    assert dev[40000.0] == pytest.approx(dev[20000.0] / 2, rel=0.05)
    assert dev[1e8] < 1e-5


def test_the_continuous_path_is_unchanged():
    """No key and sample_rate_hz = 0 are the continuous law, bit for bit, and that is the
    resolvent (j nu I - A)^-1 of the 16-state model."""
    m = Machine.reference().with_effects(ALL)
    names = list(ALL)
    absent = SteadyState(m, build_effects(m, names), 2304 * RPM, 0.07, theta0=0.3)
    zero = SteadyState(digital(m, 0.0), build_effects(digital(m, 0.0), names), 2304 * RPM, 0.07, theta0=0.3)
    assert np.array_equal(absent.X, zero.X) and np.array_equal(absent.Y, zero.Y)
    plain = Machine.reference()
    ss = steady(plain, [], 2304, 0.0)
    lm = LinearModel(plain, build_effects(plain, []), 2304 * RPM)
    assert not lm.sampled
    node = ss.index[(1, 0)]
    F = np.zeros(16, complex)
    for plane in (1, 2):   # F = Re([U, -j U] omega^2 e^{j omega t}) at the unbalance planes
        U = (2304 * RPM) ** 2 * plain.unbalance_kgm(plane)
        F += lm.B_force(plain["unbalance"][f"plane{plane}_z"]) @ np.array([U / 2, -1j * U / 2])
    by_hand = np.linalg.solve(1j * ss.nu[node] * np.eye(16) - lm.A, F)
    np.testing.assert_allclose(ss.X[node], by_hand, rtol=1e-12, atol=1e-12 * np.abs(by_hand).max())


def _det_root(lm, s0):
    """A zero of det(loop_matrix) near s0 (secant in the Laplace variable s = j nu)."""
    def f(s):
        return np.linalg.det(lm.loop_matrix(np.array([-1j * s]))[0])
    a, b = s0, s0 * (1 + 1e-3)
    fa, fb = f(a), f(b)
    for _ in range(60):
        a, fa, b = b, fb, b - fb * (b - a) / (fb - fa)
        fb = f(b)
        if abs(b - a) < 1e-13 * abs(b):
            break
    return b


@pytest.mark.parametrize("hz", [20000.0, 40000.0])
def test_modes_of_the_sampled_map_are_the_poles_of_the_frequency_domain_loop(hz):
    """The two descriptions of the sampled loop, built differently (a matrix exponential of
    the rotor under the held current with _tick's recursions, and Tustin's response times
    the hold), agree on the rotor modes to the aliases they differ by (~1e-10), while the
    modes move ~3e-3 (20 kHz) from the continuous law's, first order in T."""
    m = digital(Machine.reference(), hz)
    lm = LinearModel(m, build_effects(m, []), 3000 * RPM)
    cont = LinearModel(Machine.reference(), build_effects(Machine.reference(), []), 3000 * RPM).eigenvalues()
    lam, _ = lm.poles()
    rotor = [p for p in lam if np.isfinite(p) and 100 < p.imag < 1e4]
    assert len(rotor) == 4
    shifts = []
    for p in rotor:
        pc = min(cont, key=lambda c: abs(c - p))
        root = _det_root(lm, pc)          # started from the continuous law's pole
        assert abs(root - p) < 1e-8 * abs(p)
        shifts.append(abs(p - pc) / abs(p))
    assert 0.5e-3 * 20000 / hz < min(shifts) and max(shifts) < 1e-2 * 20000 / hz


def test_modes_and_critical_speeds_of_the_digital_controller():
    ref = Machine.reference()
    m = digital(ref, 20000.0)
    cont = LinearModel(ref, build_effects(ref, []), 0.0).rotor_modes()
    modes = LinearModel(m, build_effects(m, []), 0.0).rotor_modes()
    assert [md.whirl for md in modes] == [md.whirl for md in cont]
    for md, mc in zip(modes, cont):   # the hold's delay takes damping and adds a little stiffness
        assert md.zeta < mc.zeta and md.zeta == pytest.approx(mc.zeta, rel=0.05)
        assert md.freq_hz == pytest.approx(mc.freq_hz, rel=0.005)
    fast = LinearModel(digital(ref, 1e8), build_effects(digital(ref, 1e8), []), 0.0).rotor_modes()
    for md, mc in zip(fast, cont):
        assert md.freq_hz == pytest.approx(mc.freq_hz, rel=1e-5) and md.zeta == pytest.approx(mc.zeta, rel=1e-4)
    crit = [c["rpm"] for c in critical_speeds(m, build_effects(m, []))]
    crit_cont = [c["rpm"] for c in critical_speeds(ref, build_effects(ref, []))]
    assert len(crit) == len(crit_cont) == 2
    for c, cc in zip(crit, crit_cont):
        assert cc < c < cc * 1.005


def test_a_digital_machine_runs_its_digital_controller_from_its_steady_state():
    m = digital(Machine.reference(), 20000.0)
    assert controller_options(m, Options()).controller == "digital"
    assert controller_options(m, Options()).controller_hz == 20000.0
    assert controller_options(m, Options(controller="continuous")).controller == "continuous"
    assert controller_options(m, Options(controller_hz=40000.0)).controller_hz == 40000.0
    ref = controller_options(Machine.reference(), Options())
    assert (ref.controller, ref.controller_hz) == ("continuous", DEFAULT_CONTROLLER_HZ)
    # no settling: the run starts in the sampled loop's steady state (the I and w of just
    # after a sample), so the record is that steady state from its first sample
    res = simulate(m, [], rpm=2304, duration=0.5, settle=0.0, options=Options(progress=False))
    assert res.meta["controller"] == "digital"
    assert nrmse(res.displacements(), steady(m, [], 2304, 0.0).readings(res.t)) < 1e-5


def test_a_controller_rate_the_sampling_does_not_divide_is_refused_by_name():
    # the run samples the rotor at the controller's ticks: 25 kHz cannot be sampled at 10 kHz
    from twin.core.errors import MachineError, UsageError
    from twin.sim.engine import Simulation
    with pytest.raises(MachineError, match=r"controller\.sample_rate_hz = 25000 must be a whole multiple"):
        Simulation(digital(Machine.reference(), 25000.0), [], Options(fs=10000.0))
    with pytest.raises(UsageError, match="the digital controller rate 25000 Hz"):
        Simulation(Machine.reference(), [], Options(fs=10000.0, controller="digital", controller_hz=25000.0))


def test_simulate_takes_the_machines_controller_unless_told(tmp_path):
    f = tmp_path / "digital.toml"
    f.write_text(digital(Machine.reference(), 40000.0).to_toml())

    def sidecar(*args):
        out = tmp_path / "run.csv.gz"
        assert main(["simulate", "--rpm", "2304", "--duration", "0.05", "--settle", "0", *args,
                     "--out", str(out)]) == 0
        side = json.loads(measurement.sidecar_path(out).read_text())
        out.unlink()
        measurement.sidecar_path(out).unlink()
        return side["controller"], side["controller_hz"]

    assert sidecar("--machine", str(f)) == ("digital", 40000.0)
    assert sidecar("--machine", str(f), "--controller", "continuous") == ("continuous", None)
    assert sidecar("--machine", str(f), "--controller-hz", "20000") == ("digital", 20000.0)
    assert sidecar() == ("continuous", None)
    assert sidecar("--controller", "digital") == ("digital", 20000.0)


def test_a_digital_record_diagnosed_with_its_sampled_controller_claims_nothing(tmp_path):
    """A record made with the digital controller at 20 kHz, no effect hidden in it: with the
    machine file saying so the model is the record to the noise, and nothing is claimed.
    (With the continuous law the model is 2% off, which a fit takes for something.)"""
    m = digital(Machine.reference(), 20000.0)
    f = tmp_path / "digital.toml"
    f.write_text(m.to_toml())
    p = tmp_path / "digital.csv.gz"
    assert main(["simulate", "--machine", str(f), "--rpm", "2304", "--duration", "3", "--noise-um", "0.3",
                 "--offset-um", "5", "--seed", "3", "--settle", "0.5", "--out", str(p)]) == 0
    rep = diagnose(measurement.read(p, m), m, [])
    assert rep.verdict == []
    assert rep.nrmse < 1.1 * rep.noise_floor_nrmse
    assert not any(c.significant for c in rep.candidates)
