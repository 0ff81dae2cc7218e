"""What a run reports besides its channels: the instants the rotor reached a backup bearing."""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class TouchdownEvent:
    """The first instant the rotor axis reached the backup clearance at one bearing.

    ``x_m``, ``y_m``: where the axis was at that bearing's plane, m (stator frame)."""

    time_s: float
    bearing: int          # 1 or 2
    x_m: float
    y_m: float

    event = "touchdown"   # the kind, as the dict and the printed line name it

    @property
    def radius_m(self) -> float:
        return math.hypot(self.x_m, self.y_m)

    @property
    def angle_deg(self) -> float:
        return math.degrees(math.atan2(self.y_m, self.x_m))

    def to_dict(self) -> dict:
        """The event as plain JSON-ready values."""
        return {"event": self.event, "time_s": self.time_s, "bearing": self.bearing,
                "x_m": self.x_m, "y_m": self.y_m, "radius_m": self.radius_m, "angle_deg": self.angle_deg}

    @property
    def when(self) -> str:
        """The instant in words: t on the record's clock, and before the record begins
        (t < 0, during the settling) said so."""
        if self.time_s < 0:
            return f"at t = {self.time_s:.4f} s, during the settling ({-self.time_s:.4f} s before the record begins)"
        return f"at t = {self.time_s:.4f} s"

    def format(self) -> str:
        """One line for the terminal."""
        return (f"event: {self.event} {self.when}, bearing {self.bearing}, "
                f"{self.angle_deg:.0f} deg, radius {self.radius_m * 1e6:.0f} um")
