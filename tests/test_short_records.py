"""Short records whose model is right: no claim from the record's shortness or its sampling.

A 1-2 s record of the independent plant (tests/plant.py) at 2000 rpm with the motor's pull
(1.3 k_m, field angle 1 rad, 1 Hz slip) and 0.3 um white probe noise, sampled where a
revolution is a whole number of samples (75 at 2500 Hz, 150 at 5000 Hz): every keyphasor
crossing falls on a sample, so each pulse lands on that sample or the next by rounding, a
one-sample jitter from pulse to pulse (as a trigger's noise gives on a real machine at a
speed locked to the sampling). Read as a wandering speed, the rotor angle followed that
jitter (0.05 rad at 2500 Hz), which turned the 30 um 1X into sidebands about 6 Hz off it:
the fit stopped at 2.4 times the floor and the diagnosis reported "residual not white: a
line at 27.5 Hz" and unexplained lines at 27.47 and 39.37 Hz, one "a self-excited whirl".
Read as timing (twin.analysis.measurement.wanders), the pull fits to the floor and nothing
is left. A real line the model lacks is still reported."""
import numpy as np
import pytest

import plant
from test_independent_plant import constant
from twin.analysis import measurement
from twin.analysis.diagnosis import diagnose
from twin.core.machine import Machine
from twin.core.units import RPM

RPM_, SLIP, NOISE = 2000.0, 1.0, 0.3e-6

def pull_record(path, fs, duration, extra=None, runout=None, seed=1):
    """The plant's record of the pull at 2000 rpm, with ``extra(t)`` (4, N) m added to the
    readings and ``runout(theta)`` to the probes, written and read back."""
    m = Machine.reference()
    readings = plant.record(fs, duration, *constant(RPM_), settle=3.0, k_pull=1.3 * m.k_m, field_angle=1.0,
                            slip_hz=SLIP, runout=runout)
    n = readings.shape[1]
    t = np.arange(n) / fs
    readings = readings + NOISE * np.random.default_rng(seed).standard_normal(readings.shape)
    if extra is not None:
        readings = readings + extra(t)
    plant.write_csv(path, t, readings, np.full(n, RPM_), np.full(n, SLIP), plant.keyphasor(RPM_ * RPM * t))
    return measurement.read(path, m)


@pytest.mark.parametrize("fs,duration", [(2500.0, 1.0), (5000.0, 1.0), (2500.0, 2.0), (5000.0, 2.0), (3000.0, 1.0)])
def test_the_pulses_of_a_locked_speed_give_a_straight_angle(fs, duration):
    """Crossings on the samples: each pulse on its sample or the next (rounding), which is
    the pulses' timing, not a wander: the angle is the line through them, within a fraction
    of a sample of the true angle."""
    t = np.arange(int(fs * duration)) / fs
    theta = RPM_ * RPM * t
    details = {}
    est, _ = measurement.rotor_angle(t, np.full_like(t, RPM_), plant.keyphasor(theta), details=details)
    assert details["crossing_residual_ratio"] > 2.5          # a one-sample jitter: 3 times the quantisation
    assert details["angle_fit"] == "line", details
    err = np.angle(np.exp(1j * (est - theta)))
    assert np.max(np.abs(err)) < 0.25 * RPM_ * RPM / fs        # a quarter of a sample of angle


def test_a_right_model_on_a_short_locked_record_leaves_white_noise_and_no_line(tmp_path):
    """1 s at 2500 Hz (the other rates and lengths read the same angle, above)."""
    fs, duration = 2500.0, 1.0
    meas = pull_record(tmp_path / "pull.csv", fs, duration)
    d = diagnose(meas, Machine.reference(), [])
    assert d.verdict == ["ump"]
    assert d.fitted["ump"]["scale"] == pytest.approx(1.3, rel=0.01)
    assert d.fitted["ump"]["field_angle"] == pytest.approx(1.0, abs=0.01)
    assert d.nrmse_after < 1.1 * d.noise_floor_nrmse
    assert d.residual_white, d.residual_left
    assert d.unexplained == []


def forward_tone(f_hz, amplitude):
    """A forward whirl of ``amplitude`` m at f_hz on both planes."""
    def extra(t):
        c, s = amplitude * np.cos(2 * np.pi * f_hz * t), amplitude * np.sin(2 * np.pi * f_hz * t)
        return np.vstack([c, s, c, s])
    return extra


def runout_2x(theta):
    """0.6 um of 2X probe-track runout at each plane (y reads the track a quarter turn later)."""
    rho = [lambda phi, k=k: 0.6e-6 * np.cos(2 * phi + 0.4 + k) for k in range(2)]
    return np.array([rho[0](theta), rho[0](theta - np.pi / 2), rho[1](theta), rho[1](theta - np.pi / 2)])


def test_what_the_model_lacks_on_a_short_locked_record_is_still_found(tmp_path):
    """A 2X runout of the probe tracks (0.6 um) and a forward 0.5 um whirl at 57 Hz (no order
    of 33.3 Hz, no slip sideband) on the same 1 s record at 2500 Hz: the verdict adds the
    runout to the pull, and the one line left is at 57 Hz, on all four probes."""
    meas = pull_record(tmp_path / "more.csv", 2500.0, 1.0, extra=forward_tone(57.0, 0.5e-6), runout=runout_2x)
    d = diagnose(meas, Machine.reference(), [])
    assert d.verdict == ["ump", "runout"]
    assert not d.residual_white and abs(float(d.residual_left.split(" Hz")[0].split()[-1]) - 57.0) < 0.5
    assert [round(line.frequency_hz) for line in d.unexplained] == [57]
    line = d.unexplained[0]
    assert line.amplitude_m == pytest.approx(0.5e-6, rel=0.2)
    assert line.kind == "not_order" and line.direction == "forward" and len(line.channels) == 4
