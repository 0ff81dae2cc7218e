"""One result object for simulations and measurements alike.

Time ``t`` (s) and named channels, all sampled at the same instants:
- ``x1, y1, x2, y2``: sensor-plane displacements (probe readings), m (``DISPLACEMENTS``)
- ``i_b1x, i_b1y, i_b2x, i_b2y``: the coil pairs' control currents, A, when a run or a
  file has them (``CURRENTS``)
- ``speed_rpm``: shaft speed, rpm; ``slip_hz``: field minus shaft frequency, Hz
- ``keyphasor``: 1 on the first sample at or after the reference mark passes the x probes
- ``theta``: rotor angle from the keyphasor mark, rad (unwrapped)
- ``force.<effect>.<plane>.<x|y|z>``: force of each effect at each of its planes, N
Files, analysis and recordings all read this object.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DISPLACEMENTS = ("x1", "y1", "x2", "y2")          # the four probe channels, every layer's
CURRENTS = ("i_b1x", "i_b1y", "i_b2x", "i_b2y")   # A, the coil pairs the probes x1, y1, x2, y2 control
BEARING_AXES = tuple(c.removeprefix("i_") for c in CURRENTS)   # b1x ... b2y: the axes an injection goes into
#: an injection record's test signals per axis (docs/measurement-format.md): added to the
#: sensor signal before the controller, V (``_v``), or to the control current, A (``_a``)
INJECTIONS = tuple(f"inj_{axis}_{at}" for axis in BEARING_AXES for at in ("v", "a"))


def injection_point(column: str) -> tuple[int, str]:
    """(axis index 0-3 in BEARING_AXES, "v" or "a") of an injection column ``inj_<axis>_<at>``."""
    _, axis, at = column.split("_")
    return BEARING_AXES.index(axis), at
UNITS = {**dict.fromkeys(DISPLACEMENTS, "m"), **dict.fromkeys(CURRENTS, "A"),
         **{c: "V" if c.endswith("_v") else "A" for c in INJECTIONS}, "speed_rpm": "rpm", "slip_hz": "Hz",
         "keyphasor": "1", "theta": "rad"}


@dataclass
class Result:
    t: np.ndarray
    channels: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)
    events: list = field(default_factory=list)   # what happened in a run (twin.sim.events.TouchdownEvent)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.channels[name]
        except KeyError:
            raise KeyError(f"no channel {name!r}; channels: {', '.join(self.channels)}") from None

    def __contains__(self, name: str) -> bool:
        return name in self.channels

    def __len__(self) -> int:
        return len(self.t)

    @property
    def step(self) -> float:
        """Sampling interval, s: the record's span over its intervals. (Not the median
        interval: a time column written to 6 decimals reads 3000 Hz as 3003 Hz that way.)"""
        return float(self.t[-1] - self.t[0]) / (len(self.t) - 1) if len(self.t) > 1 else float("nan")

    @property
    def fs(self) -> float:
        """Sampling rate, Hz."""
        return 1.0 / self.step

    @property
    def mask(self) -> np.ndarray | None:
        """The samples kept (a boolean array, False at a masked dropout), or None when all are kept."""
        return self.meta.get("mask")

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) + 1.0 / self.fs if len(self.t) > 1 else 0.0

    def displacements(self) -> np.ndarray:
        """The four displacement channels as a (4, N) array, m."""
        return np.vstack([self.channels[c] for c in DISPLACEMENTS])

    def unit(self, name: str) -> str:
        return "N" if name.startswith("force.") else UNITS.get(name, "")

    def forces(self) -> dict[str, np.ndarray]:
        return {k: v for k, v in self.channels.items() if k.startswith("force.")}

    def slice(self, t0: float, t1: float) -> "Result":
        """The samples with t0 <= t < t1 (copies): found by bisection when t rises, as a
        record's does (a ramp's windows cut hundreds of slices), else by a mask."""
        if self._rising():
            a, b = np.searchsorted(self.t, [t0, t1], side="left")
            pick = slice(int(a), int(b))
            return Result(self.t[pick].copy(), {k: v[pick].copy() for k, v in self.channels.items()},
                          dict(self.meta), list(self.events))
        m = (self.t >= t0) & (self.t < t1)
        return Result(self.t[m], {k: v[m] for k, v in self.channels.items()}, dict(self.meta), list(self.events))

    def _rising(self) -> bool:
        """Whether t rises strictly (checked once per record and time axis)."""
        if getattr(self, "_rising_t", None) is not self.t:
            self._rising_t, self._rising_value = self.t, bool(np.all(np.diff(self.t) > 0))
        return self._rising_value

    def with_channels(self, **chans) -> "Result":
        c = dict(self.channels)
        c.update(chans)
        return Result(self.t, c, dict(self.meta), list(self.events))


def keyphasor_from_angle(theta: np.ndarray, before: np.ndarray | None = None) -> np.ndarray:
    """1 on the first sample at or after each pass of theta through a multiple of 2 pi into a
    revolution not reached before (a rotor at rest that jitters about the mark by 1e-12 rad
    gives one pulse, not one each time it turns back); ``before``: the angles of the samples
    before these (a streamed block's predecessors), which count as reached."""
    theta = np.asarray(theta)
    rev = np.floor(theta / (2 * np.pi))
    kp = np.zeros(len(rev), dtype=np.int8)
    if not len(rev):
        return kp
    had = before is not None and len(before)
    start = np.floor(np.max(before) / (2 * np.pi)) if had else -np.inf
    reached = np.maximum.accumulate(np.maximum(rev, start))
    kp[1:] = (rev[1:] > reached[:-1]).astype(np.int8)
    if had:
        kp[0] = rev[0] > start
    else:
        frac = theta[0] / (2 * np.pi)
        kp[0] = 0 <= frac - np.floor(frac) < 1e-9   # a crossing exactly at the first sample
    return kp
