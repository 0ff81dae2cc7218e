"""What the probes add to a simulated run: white noise and a constant offset per channel."""
from __future__ import annotations

import numpy as np

from twin.core.result import DISPLACEMENTS
from twin.core.units import UM


def add_sensor_errors(res, noise_um: float, offset_um: float, seed: int):
    """Probe noise (white, RMS noise_um) and a constant offset per channel (uniform in
    +-offset_um), drawn from one generator seeded with ``seed``."""
    if res is None or (noise_um <= 0 and offset_um <= 0):
        return res
    rng = np.random.default_rng(seed)
    channels = {}
    for name in DISPLACEMENTS:
        offset = rng.uniform(-offset_um, offset_um) * UM if offset_um > 0 else 0.0
        noise = rng.normal(0.0, noise_um * UM, len(res)) if noise_um > 0 else 0.0
        channels[name] = res[name] + offset + noise
    out = res.with_channels(**channels)
    out.meta.update({"noise_um_rms": noise_um, "offset_um_max": offset_um, "seed": seed})
    return out
