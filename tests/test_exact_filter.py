"""The AMB's derivative filters integrated exactly (twin.sim.kernel): the step is set by the
rotor's accuracy, not by the filters' stiffness (tau_d = 50 us, |lambda| ~ 2e4 1/s, which
plain RK4 would limit to dt <= 1.25e-4 s). Held against the harmonic steady state."""
import numpy as np
import pytest

from twin.analysis.signals import nrmse
from twin.effects import build_effects
from twin.linear.harmonic import SteadyState
from twin.sim.engine import Options, Simulation
from twin.sim.kernel import N_HISTORY, lag_weights
from twin.core.profile import SpeedProfile


def error_against_steady_state(machine, names, rpm, dt=None, fs=5000.0, duration=0.4, start="steady"):
    """(NRMSE of a run started at t = 0 against the harmonic steady state, the step it took)."""
    opts = Options(progress=False, fs=fs, record_forces=False, **({"dt": dt} if dt else {}))
    sim = Simulation(machine, names, opts)
    res = sim.run(SpeedProfile.constant(machine, rpm, duration, settle=0.0), start=start)
    ss = SteadyState(machine, build_effects(machine, names), rpm * np.pi / 30, float(res["slip_hz"][0]))
    return nrmse(res.displacements(), ss.readings(res.t)), sim.model.opt.timestep


def test_the_default_step_is_one_sample_and_the_filters_do_not_limit_it(machine):
    sim = Simulation(machine, [], Options(progress=False))
    assert sim.model.opt.timestep == pytest.approx(2e-4) and sim.steps_per_sample == 1
    assert sim.stable_step() > 5e-3      # the rotor's modes (~320 1/s), not the filters (~2e4 1/s)


@pytest.mark.parametrize("rpm", [2000.0, 3000.0])
def test_the_critical_speeds_at_the_default_step_are_the_harmonic_steady_state(machine, rpm):
    # where the response is most sensitive to the derivative (damping) term; measured 6.8e-8 and 1.8e-7
    err, dt = error_against_steady_state(machine, [], rpm)
    assert dt == pytest.approx(2e-4)
    assert err < 5e-7


def test_halving_the_step_divides_the_error_by_more_than_eight(machine):
    # a scheme that treated the filters to second order would gain only 4 (the chord of the
    # stage inputs, exponentially weighted, did: 3.5e-5 at 2e-4 s); measured 33
    coarse, dt_coarse = error_against_steady_state(machine, [], 2000.0, dt=4e-4, fs=2500.0)
    fine, dt_fine = error_against_steady_state(machine, [], 2000.0)
    assert (dt_coarse, dt_fine) == pytest.approx((4e-4, 2e-4))
    assert coarse / fine > 8


def test_the_filters_see_the_rate_of_what_reading_laws_add(machine):
    # 3X runout at 3600 rpm: the controller's derivative acts on d(runout)/dt (k omega = 1130 1/s);
    # leaving it out of the filters' input would be an error of order one in its response; measured 7.4e-7
    m = machine.with_effects({"runout": {"a13": 3e-6, "psi13": 0.4, "a21": 2e-6}})
    err, _ = error_against_steady_state(m, ["runout"], 3600.0)
    assert err < 3e-6


def test_a_start_at_rest_follows_the_fine_step_run(machine):
    # levitated start at speed: the unbalance's force begins at t = 0, a kink in the filters'
    # input that their history has not seen; measured 1.4e-6 of the same run at 2.5e-5 s
    def run(dt):
        sim = Simulation(machine, [], Options(progress=False, dt=dt, record_forces=False))
        return sim.run(SpeedProfile.constant(machine, 2000.0, 0.1, settle=0.0), start="levitated")
    fine, coarse = run(2.5e-5), run(2e-4)
    assert nrmse(fine.displacements(), coarse.displacements()) < 1e-5


def test_the_lag_weights_are_exact_for_a_cubic():
    # C = -tau (P' - tau P'' + tau^2 P''') of u = P(t), from the rates at the step starts (rows 0
    # and 3) or at the stage and the newest three step starts (rows 1 and 2)
    h, tau = 2e-4, 5e-5
    P = np.poly1d([3e9, -2e6, 5e2, 7.0])   # a cubic in t (s)
    lag = lambda t: -tau * (P.deriv(1)(t) - tau * P.deriv(2)(t) + tau ** 2 * P.deriv(3)(t))
    W = lag_weights(h, tau)
    steps = -h * np.arange(N_HISTORY)
    for j, s in enumerate((0.0, 0.5 * h, h, -h)):
        nodes = np.concatenate([[s], steps[:-1]]) if j in (1, 2) else steps
        assert W[j, :N_HISTORY] @ P(nodes) == pytest.approx(lag(s), rel=1e-9)
        assert W[j, N_HISTORY] == pytest.approx(np.exp(-abs(s) / tau))
