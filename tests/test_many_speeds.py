"""Several records of one machine diagnosed together, on records of the independent plant
(tests/plant.py): a wrong balance state and a 1X runout, which one speed cannot tell
apart, are both found from two speeds, each within 15%; from one speed the report names
the unbalance and says, from the Jacobian of the fit, which quantities it cannot separate."""
import json
import math

import numpy as np
import pytest

from test_unbalance_fit import balance_state, write_record
from twin.analysis import measurement
from twin.analysis.diagnosis import diagnose, diagnose_records
from twin.cli.main import main
from twin.core.machine import Machine

RUNOUT_M, RUNOUT_PHASE = 3e-6, 0.5     # 1X runout of plane 1's probe track
SCALE = 1.25                           # the true balance state: the machine file's times this
SPEEDS = (1230.0, 2610.0)              # rpm; neither a whole number of samples per revolution at 5 kHz


def runout(theta):
    """rho_1(phi) = a cos(phi + psi) at plane 1: the x probe reads it at theta, the y probe at theta - pi/2."""
    out = np.zeros((4, len(theta)))
    out[0] = RUNOUT_M * np.cos(theta + RUNOUT_PHASE)
    out[1] = RUNOUT_M * np.cos(theta - math.pi / 2 + RUNOUT_PHASE)
    return out


@pytest.fixture(scope="module")
def two_speeds(tmp_path_factory):
    root = tmp_path_factory.mktemp("speeds")
    m = balance_state(SCALE)
    return [write_record(root / f"r{rpm:.0f}.csv", rpm, m, seed=i + 3, runout=runout) for i, rpm in enumerate(SPEEDS)]


def truth_unbalance():
    m = balance_state(SCALE)
    return [complex(*m["unbalance"][f"plane{j}_g_mm"]) for j in (1, 2)]


def test_one_speed_names_what_it_cannot_separate(two_speeds):
    machine = Machine.reference()
    d = diagnose(measurement.read(two_speeds[1], machine), machine, [])
    assert d.verdict == ["unbalance"]
    said = [n for n in d.notes if "not separable" in n]
    assert len(said) == 1
    assert all(q in said[0] for q in ("unbalance at plane 1", "1X runout at plane 1", "add a record at another speed"))


@pytest.mark.slow
def test_two_speeds_find_the_balance_state_and_the_runout(two_speeds, tmp_path):
    out = tmp_path / "joint.json"
    assert main(["diagnose", *map(str, two_speeds), "--json", str(out), "--apply", str(tmp_path / "fit.toml")]) == 0
    d = json.loads(out.read_text())
    assert sorted(d["verdict"]) == ["runout", "unbalance"]
    assert d["measurement"] == list(map(str, two_speeds))
    assert [r["rpm_min"] for r in d["records"]] == list(SPEEDS)
    for r in d["records"]:      # each record down to its own noise
        assert r["nrmse_after"] < 1.25 * r["noise_floor_nrmse"]
    fitted = d["fitted"]["unbalance"]
    for j, truth in zip((1, 2), truth_unbalance()):
        got = complex(fitted[f"plane{j}_x_gmm"], fitted[f"plane{j}_y_gmm"])
        assert abs(got - truth) < 0.15 * abs(truth), j
    run = d["fitted"]["runout"]
    got = run["a11"] * complex(math.cos(run["psi11"]), math.sin(run["psi11"]))
    assert abs(got - RUNOUT_M * complex(math.cos(RUNOUT_PHASE), math.sin(RUNOUT_PHASE))) < 0.15 * RUNOUT_M
    assert run["a21"] < 0.15 * RUNOUT_M
    # the shared fit, written by --apply, holds each record at its noise floor
    fit_machine = Machine.load(tmp_path / "fit.toml")
    for path, r in zip(two_speeds, d["records"]):
        again = diagnose_records([measurement.read(path, fit_machine)], fit_machine, None, max_effects=0)
        assert again.nrmse == pytest.approx(r["nrmse_after"], rel=0.05)


def test_ramp_windows_hold_the_independent_plant(tmp_path):
    """A spin-down of the plant through the 33 Hz modes, held against the true model on the
    quasi-steady windows: the error is within the floor the diagnosis counts for it
    (quasi_steady_share of the sweep rate), and the windows cover every sample."""
    import plant
    from twin.analysis.diagnosis.problem import quasi_steady_share
    from twin.analysis.ramp_evaluator import RampEvaluator, sweep_rate, window_speed_change
    from twin.core.units import RPM

    fs, duration, w0 = 5000.0, 4.0, 2300 * RPM
    alpha = -600 * RPM / duration
    theta = lambda t: w0 * t + 0.5 * alpha * t * t
    readings = plant.record(fs, duration, theta, lambda t: w0 + alpha * t, lambda t: np.full_like(t, alpha),
                            gain_factors=(0.9, 1.1, 1.05, 0.95), settle=1.0)
    t = np.arange(readings.shape[1]) / fs
    path = tmp_path / "ramp.csv"
    plant.write_csv(path, t, readings, (w0 + alpha * t) / RPM, np.full_like(t, 0.05), plant.keyphasor(theta(t)))
    machine = Machine.reference()
    meas = measurement.read(path, machine)
    ramp = RampEvaluator(meas, max_change=window_speed_change(meas, machine))
    assert int(np.sum(ramp.windows.lengths)) == len(meas)
    model = machine.with_effects({"anisotropy": {"delta1": 0.1, "delta2": -0.05}})
    eta = sweep_rate(meas, machine)
    error = ramp.nrmse(model, ["anisotropy"])
    assert 0 < eta < 0.05
    assert error < 0.5 * quasi_steady_share(eta)
    wrong = machine.with_effects({"anisotropy": {"delta1": 0.08, "delta2": -0.05}})
    assert ramp.nrmse(wrong, ["anisotropy"]) > 3 * error      # and it sees a 20% error of delta1


@pytest.mark.slow
def test_an_attenuated_pull_at_two_speeds_is_the_rotor_cage(tmp_path):
    """The plant's pull turned and weakened by 1/(1 + j 2 pi f_slip tau) (Arkkio), at two
    speeds with two slips: the joint verdict is exactly ump_eddy, tau within 20%."""
    import plant
    from twin.core.units import RPM

    machine = Machine.reference()
    tau, scale, field_angle = 0.2, 1.5, 1.0
    records = []
    for i, (rpm, slip) in enumerate(((1800.0, 0.5), (2600.0, 1.0))):
        w = rpm * RPM
        readings = plant.record(5000.0, 2.0, lambda t: w * t, lambda t: np.full_like(t, w), lambda t: np.zeros_like(t),
                                k_pull=scale * plant.K_M, field_angle=field_angle, slip_hz=slip,
                                pull_factor=1 / complex(1, 2 * math.pi * slip * tau))
        n = readings.shape[1]
        t = np.arange(n) / 5000.0
        readings = readings + 0.3e-6 * np.random.default_rng(i + 1).standard_normal(readings.shape)
        path = tmp_path / f"eddy{rpm:.0f}.csv"
        plant.write_csv(path, t, readings, np.full(n, rpm), np.full(n, slip), plant.keyphasor(w * t))
        records.append(measurement.read(path, machine))
    d = diagnose_records(records, machine, [])
    assert d.verdict == ["ump_eddy"]
    assert d.fitted["ump_eddy"]["tau"] == pytest.approx(tau, rel=0.2)
    assert d.fitted["ump"]["scale"] == pytest.approx(scale, rel=0.1)
    assert all(r.nrmse_after < 1.25 * r.noise_floor_nrmse for r in d.records)


@pytest.mark.slow
def test_a_ramp_is_diagnosed_on_quasi_steady_windows(tmp_path):
    """A spin-down of the plant with anisotropy, 3000 -> 2000 rpm in 3 s, diagnosed on the
    harmonic windows: exactly anisotropy, delta within 2% of the truth, the error at the
    noise floor, and MuJoCo runs of the final model agree."""
    import plant
    from twin.core.units import RPM

    fs, duration, w0 = 5000.0, 3.0, 3000 * RPM
    alpha = -1000 * RPM / duration
    theta = lambda t: w0 * t + 0.5 * alpha * t * t
    readings = plant.record(fs, duration, theta, lambda t: w0 + alpha * t, lambda t: np.full_like(t, alpha),
                            gain_factors=(0.9, 1.1, 1.05, 0.95), settle=1.0)
    readings = readings + 0.3e-6 * np.random.default_rng(4).standard_normal(readings.shape)
    t = np.arange(readings.shape[1]) / fs
    path = tmp_path / "spin_down.csv"
    plant.write_csv(path, t, readings, (w0 + alpha * t) / RPM, np.full_like(t, 0.05), plant.keyphasor(theta(t)))
    machine = Machine.reference()
    d = diagnose(measurement.read(path, machine), machine, [], ramp_windows=True)
    assert d.engine == "harmonic windows"
    assert d.verdict == ["anisotropy"]
    assert d.fitted["anisotropy"]["delta1"] == pytest.approx(0.1, rel=0.02)
    assert d.fitted["anisotropy"]["delta2"] == pytest.approx(-0.05, rel=0.02)
    assert d.nrmse_after < 1.25 * d.noise_floor_nrmse
    assert d.nrmse_by_runs < 1.25 * d.noise_floor_nrmse


@pytest.mark.slow
def test_a_ramp_sampled_at_2_khz_claims_nothing_its_keyphasor_put_there(tmp_path):
    """A spin-down of the plant with anisotropy alone, 3600 -> 1600 rpm at 100 rpm/s,
    sampled at 2 kHz: the keyphasor's crossings are known to 0.5 ms (0.19 rad of a turn
    at 3600 rpm), and the angle's quintic through them errs by ~4 mrad RMS beyond the
    alignment's angle and drift. Before the alignment held the quintic's own terms
    (ramp_evaluator.angle_term_bounds), that error turned the 1X back and forth and the
    verdict was anisotropy, ump_eddy and unbalance. Now exactly anisotropy, delta to 1%."""
    import plant
    from twin.core.units import RPM

    fs, duration, w0 = 2000.0, 20.0, 3600 * RPM
    alpha = -2000 * RPM / duration
    theta = lambda t: w0 * t + 0.5 * alpha * t * t
    slip = plant.slip_at(2600.0)
    readings = plant.record(fs, duration, theta, lambda t: w0 + alpha * t, lambda t: np.full_like(t, alpha),
                            gain_factors=(0.92, 1.08, 1.04, 0.96), settle=2.0)
    rng = np.random.default_rng(6)
    readings = readings + 0.3e-6 * rng.standard_normal(readings.shape) + rng.uniform(-5e-6, 5e-6, (4, 1))
    t = np.arange(readings.shape[1]) / fs
    path = tmp_path / "spin_down_2khz.csv"
    plant.write_csv(path, t, readings, (w0 + alpha * t) / RPM, np.full_like(t, slip), plant.keyphasor(theta(t)))
    machine = Machine.reference()
    meas = measurement.read(path, machine)
    assert meas.meta["angle_fit"] == "polynomial of degree 5"
    d = diagnose(meas, machine, [])
    assert d.verdict == ["anisotropy"]
    assert d.fitted["anisotropy"]["delta1"] == pytest.approx(0.08, rel=0.01)
    assert d.fitted["anisotropy"]["delta2"] == pytest.approx(-0.04, rel=0.01)


def test_a_plain_pull_on_a_ramp_is_not_called_attenuated(tmp_path):
    """A spin-down of the plant with a strong plain pull (k_m x 2.5, no rotor-cage
    attenuation), 3000 -> 2400 rpm in 3 s at 0.7 Hz slip. Fitted at the model-as-given's
    alignment (pinned at a corner of the keyphasor's bounds), the pull left a misalignment
    that ump_eddy's extra phase took up, and the verdict was ump_eddy (tau 0.034 s): a
    confident false claim. Each candidate now fits the ramp's alignment with its
    parameters: exactly ump, its scale and field angle close to the plant's."""
    import plant
    from twin.core.units import RPM

    fs, duration, w0 = 5000.0, 3.0, 3000 * RPM
    alpha = -600 * RPM / duration
    theta = lambda t: w0 * t + 0.5 * alpha * t * t
    machine = Machine.reference()
    readings = plant.record(fs, duration, theta, lambda t: w0 + alpha * t, lambda t: np.full_like(t, alpha),
                            k_pull=2.5 * plant.K_M, field_angle=1.9, slip_hz=0.7, settle=1.0)
    rng = np.random.default_rng(25)
    readings = readings + 0.3e-6 * rng.standard_normal(readings.shape) + rng.uniform(-5e-6, 5e-6, (4, 1))
    t = np.arange(readings.shape[1]) / fs
    path = tmp_path / "spin_down_pull.csv"
    plant.write_csv(path, t, readings, (w0 + alpha * t) / RPM, np.full_like(t, 0.7), plant.keyphasor(theta(t)))
    d = diagnose(measurement.read(path, machine), machine, [], ramp_windows=True)
    assert d.engine == "harmonic windows"
    assert d.verdict == ["ump"]
    assert d.fitted["ump"]["scale"] == pytest.approx(2.5, rel=0.03)
    assert abs(d.fitted["ump"]["field_angle"] - 1.9) < 0.05
    assert d.nrmse_after < 1.1 * d.noise_floor_nrmse
