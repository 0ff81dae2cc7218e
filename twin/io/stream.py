"""A run's measurement file written as the run makes it: each block of samples, with its
coil currents and probe errors, goes to the file as it arrives, so a run of any length
holds only a few blocks (``MeasurementStream``, the engine's ``on_block`` with
``keep=False``). The file is the one the kept record would give, byte for byte: the same
currents, and the probe errors drawn in the order ``twin.sim.sensors.add_sensor_errors``
draws them (``ProbeErrors``)."""
from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np

from twin.analysis import measurement
from twin.core.errors import UsageError
from twin.core.files import BackgroundWriter, temporary_beside
from twin.core.result import DISPLACEMENTS
from twin.core.units import UM
from twin.sim.currents import with_currents

BLOCK_S = 2.0          # s of record a block: few blocks, each small (10000 samples at 5 kHz)
_REPLAY = 1 << 20      # normals drawn at a time when the generator is brought to a channel's start


class ProbeErrors:
    """The probe noise and offsets of ``add_sensor_errors(res, noise_um, offset_um, seed)``
    for a record of ``n`` samples, added block by block: the same numbers, as each channel
    has its own copy of the one generator, brought to where that channel's draws begin (its
    offset, then its n normals, channel after channel)."""

    def __init__(self, noise_um: float, offset_um: float, seed: int, n: int):
        self.noise, self.offset_um, self.seed, self.n = noise_um * UM, offset_um, seed, n
        self.on = noise_um > 0 or offset_um > 0
        self._gens: list | None = None

    def _start(self):
        self._gens, self._offsets = [], []
        for k in range(len(DISPLACEMENTS)):
            rng = np.random.default_rng(self.seed)
            for _ in range(k):          # the channels before this one: their offset and noise
                self._draw_offset(rng)
                for i in range(0, self.n if self.noise > 0 else 0, _REPLAY):
                    rng.normal(0.0, self.noise, min(_REPLAY, self.n - i))
            self._offsets.append(self._draw_offset(rng))
            self._gens.append(rng)

    def _draw_offset(self, rng) -> float:
        return rng.uniform(-self.offset_um, self.offset_um) * UM if self.offset_um > 0 else 0.0

    def __call__(self, block):
        """``block`` with the probe errors of its samples (the blocks in order)."""
        if not self.on:
            return block
        if self._gens is None:
            self._start()
        channels = {}
        for name, rng, offset in zip(DISPLACEMENTS, self._gens, self._offsets):
            noise = rng.normal(0.0, self.noise, len(block)) if self.noise > 0 else 0.0
            channels[name] = block[name] + offset + noise
        return block.with_channels(**channels)


class MeasurementStream:
    """The engine's ``on_block(block, i0, i1)`` of a streamed run (keep=False) that writes
    the measurement file ``path`` (Parquet when it ends in .parquet, gzip when in .gz) under a
    temporary name beside it, in a thread beside the run (``BackgroundWriter``): each block with its coil currents (``with_currents``) and its probe errors
    (``ProbeErrors``). ``close(sidecar)`` renames the file into place and writes the sidecar
    beside it; ``abort()`` leaves no file. ``samples``, ``duration``: what was written."""

    def __init__(self, path, machine, names, noise_um: float, offset_um: float, seed: int):
        self.path, self.machine, self.names = Path(path), machine, list(names)
        if self.path.exists() and not self.path.is_file():
            raise UsageError(f"{self.path}: not a regular file; refusing to replace it")
        self._errors_of = (noise_um, offset_um, seed)
        self.errors: ProbeErrors | None = None
        self.samples, self.fs = 0, None
        self._fd, self._tmp = temporary_beside(self.path)
        self._file = os.fdopen(self._fd, "wb")
        self._out = measurement.RecordWriter(self._file, self.path)
        self._writer = BackgroundWriter()

    def __call__(self, block, i0: int, i1: int):
        if self.errors is None:
            self.errors = ProbeErrors(*self._errors_of, n=int(block.meta["samples"]))
            self.fs = float(block.meta["fs"])
        block = self.errors(with_currents(block, self.machine, self.names))
        self._writer.put(functools.partial(self._out.write, block, 0.0))
        self.samples = i1

    @property
    def duration(self) -> float:
        return self.samples / self.fs if self.fs else 0.0

    def close(self, sidecar: dict | None = None) -> None:
        """The file into place (atomically), then its sidecar."""
        try:
            self._writer.finish()
            self._out.close(sidecar)
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        if sidecar is not None:
            measurement.write_sidecar(self.path, sidecar)

    def abort(self) -> None:
        """No file: the temporary one removed."""
        self._writer.stop()
        try:
            self._file.close()
        except OSError:
            pass
        try:
            os.unlink(self._tmp)
        except OSError:
            pass
