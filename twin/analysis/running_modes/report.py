"""The report of ``twin ringing``: the modes a running record's random forces ring, each
held against the model's, with what would move the model's onto them."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from twin.analysis.running_modes.fitting import P_FALSE, ModeFit


@dataclass(frozen=True)
class Sensitivity:
    """How one machine value moves a model mode: Hz and zeta per +1% of it, and the change
    (relative) that would put the model's frequency on the measured one, with its standard
    error (from the measured frequency's)."""
    value: str
    what: str
    freq_hz_per_pct: float
    zeta_per_pct: float
    change: float
    change_stderr: float

    def to_dict(self) -> dict:
        return {"value": self.value, "what": self.what, "freq_hz_per_pct": self.freq_hz_per_pct,
                "zeta_per_pct": self.zeta_per_pct, "change": self.change, "change_stderr": self.change_stderr}


@dataclass(frozen=True)
class RunningMode:
    """A mode read from the record (``fit``) and the model's it is held against (f Hz, zeta,
    whirl; NaN where the model has none), with each machine value's sensitivity, largest first."""
    fit: ModeFit
    model_freq_hz: float
    model_zeta: float
    model_whirl: str
    sensitivities: list[Sensitivity]

    @property
    def departure_sigmas(self) -> float:
        """(measured - model frequency) over the measured frequency's standard error."""
        return (self.fit.freq_hz - self.model_freq_hz) / self.fit.freq_stderr_hz

    def to_dict(self) -> dict:
        f = self.fit
        return {"shape": f.shape, "whirl": f.whirl, "freq_hz": f.freq_hz, "freq_stderr_hz": f.freq_stderr_hz,
                "zeta": f.zeta, "zeta_stderr": f.zeta_stderr, "plane_ratio_re": f.plane_ratio.real,
                "plane_ratio_im": f.plane_ratio.imag, "forward_share": f.forward_share,
                "peak_over_noise": f.peak_over_noise, "threshold": f.threshold, "fitted_bins": f.fitted_bins,
                "model": {"freq_hz": self.model_freq_hz, "zeta": self.model_zeta, "whirl": self.model_whirl},
                "departure_sigmas": self.departure_sigmas,
                "sensitivities": [s.to_dict() for s in self.sensitivities]}

    def format(self) -> list[str]:
        f = self.fit
        lines = [f"  {f.shape} {f.freq_hz:.2f} Hz \u00b1 {f.freq_stderr_hz:.2f} (\u03b6 {f.zeta:.3f} \u00b1 "
                 f"{f.zeta_stderr:.3f}), model {self.model_freq_hz:.2f} Hz (\u03b6 {self.model_zeta:.3f}): "
                 f"{self.departure_sigmas:+.1f} sigma; {f.whirl}, plane 2/1 {f.plane_ratio.real:+.2f}, "
                 f"{10 * math.log10(max(f.peak_over_noise, 1e-12)):.0f} dB over the probe noise"]
        lines.append(f"    {'+1% of':<54} moves f     moves \u03b6   alone onto the measured")
        lines += [f"    {names:<54} {s.freq_hz_per_pct:+7.3f} Hz  {s.zeta_per_pct:+8.4f}   "
                  f"{change_text(s.change, s.change_stderr, s.freq_hz_per_pct)}"
                  for names, s in alike(self.sensitivities)]
        return lines


@dataclass(frozen=True)
class SingleValue:
    """One change of a machine value for all the measured modes at once: relative change,
    standard error, and the chi-square of the modes' frequencies after it (``dof`` = modes - 1)."""
    value: str
    change: float
    change_stderr: float
    chi2: float
    dof: int

    def to_dict(self) -> dict:
        return {"value": self.value, "change": self.change, "change_stderr": self.change_stderr,
                "chi2": self.chi2, "dof": self.dof}

    def format(self) -> str:
        fit = f", chi2 {self.chi2:.2g} on {self.dof}" if self.dof > 0 and math.isfinite(self.chi2) else ""
        return f"  {self.value:<26} {change_text(self.change, self.change_stderr)}{fit}"


def alike(rows: list[Sensitivity]) -> list[tuple[str, Sensitivity]]:
    """The rows with their names, those that move the mode alike (the loop's gains: k_i,
    the probes', the amplifier's) joined under one."""
    out: list[tuple[list[str], Sensitivity]] = []
    for s in rows:
        same = [names for names, t in out if math.isclose(t.freq_hz_per_pct, s.freq_hz_per_pct, rel_tol=1e-6)
                and math.isclose(t.zeta_per_pct, s.zeta_per_pct, rel_tol=1e-6, abs_tol=1e-9)]
        if same:
            same[0].append(s.value)
        else:
            out.append(([s.value], s))
    return [(", ".join(names), s) for names, s in out]


def change_text(change: float, stderr: float, slope: float | None = None) -> str:
    if slope is not None and abs(slope) < 1e-4:
        return "does not move it"
    if not math.isfinite(change):
        return "beyond +-50%"
    return f"{100 * change:+.1f}% \u00b1 {100 * stderr:.1f}%"


@dataclass(frozen=True)
class RunningModes:
    """The modes of a running record (claimed: above the probe noise at P_FALSE), against the
    model at its speed."""
    measurement: str | None
    rpm: float
    effects: list[str]
    band_hz: tuple[float, float]
    duration_s: float
    segments: int
    resolution_hz: float
    modes: list[RunningMode]
    unclaimed: list[ModeFit] = field(default_factory=list)
    single_values: list[SingleValue] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"measurement": self.measurement, "rpm": self.rpm, "effects": list(self.effects),
                "band_hz": list(self.band_hz), "duration_s": self.duration_s, "segments": self.segments,
                "resolution_hz": self.resolution_hz, "p_false": P_FALSE,
                "modes": [m.to_dict() for m in self.modes],
                "unclaimed": [{"freq_hz": u.freq_hz, "shape": u.shape, "peak_over_noise": u.peak_over_noise,
                               "threshold": u.threshold} for u in self.unclaimed],
                "single_values": [s.to_dict() for s in self.single_values]}

    def format(self) -> str:
        lines = [f"measurement   {self.measurement}",
                 f"model         {', '.join(self.effects)} at {self.rpm:.1f} rpm",
                 f"spectra       {self.duration_s:.1f} s, Welch {self.segments} segments, "
                 f"{self.resolution_hz:.2f} Hz; the rotation's lines removed",
                 f"band          {self.band_hz[0]:g}-{self.band_hz[1]:g} Hz, a mode claimed where it stands above "
                 f"the probe noise (false-claim rate {P_FALSE:g})"]
        if not self.modes:
            lines.append("modes         none rung above the probe noise (no broadband forces ring the rotor)")
            return "\n".join(lines)
        lines.append("modes rung by the record's random forces (measured, then the model's)")
        for m in self.modes:
            lines += m.format()
        if self.single_values:
            lines.append(f"one value for the {len(self.modes)} modes (least squares on their frequencies)")
            lines += [s.format() for s in self.single_values]
        return "\n".join(lines)
