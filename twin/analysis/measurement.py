"""Measurement files (shared/reference/measurement-format.md): read, check, write.

Reading rebuilds the rotor angle from the keyphasor by a regression over all
pulses, or, when the speed wanders beyond what that regression can follow, by a smoothing
spline through every crossing (``rotor_angle``). A pulse marks the first sample at or
after the mark passes the x probes, so each crossing lies on average half a sample
before its pulse. Probe offsets (each
channel's mean) are removed and kept in ``meta["probe_offsets_m"]``.
"""
from __future__ import annotations

import gzip
import io
import json
import math
import zlib
from pathlib import Path

import numpy as np

from twin.core.errors import MeasurementError
from twin.core.files import atomic_write, atomic_write_bytes  # noqa: F401  (the writers' home)
from twin.core.result import DISPLACEMENTS, Result

REQUIRED = ("t", "x1", "y1", "x2", "y2", "speed_rpm")
OPTIONAL = ("slip_hz", "keyphasor")
COLUMNS = REQUIRED + OPTIONAL
GAP_WITHOUT_MACHINE = 0.75e-3   # m, the bearing gap displacements are checked against when no machine is given


def _open_text(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise MeasurementError(f"{path}: cannot read ({e.strerror})") from None
    if raw[:2] == b"\x1f\x8b" or path.suffix == ".gz":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as e:
            raise MeasurementError(f"{path}: bad gzip stream ({e})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise MeasurementError(f"{path}: not a text file (byte {e.start} is not UTF-8)") from None


def read(path, machine=None, allow_gaps: bool = False) -> Result:
    """Read and check a measurement file; return a Result with ``theta`` rebuilt."""
    path = Path(path)
    header, body = _header_and_body(path, _open_text(path))
    columns = {c: header.index(c) for c in COLUMNS if c in header}
    data = _parse(path, body, len(header), columns)
    channels = {c: data[:, i] for i, c in enumerate(columns)}
    _check_finite(path, data, list(columns), allow_gaps)
    t, speed = channels["t"], channels["speed_rpm"]
    _check_time(path, t)
    _check_displacements(path, channels, machine["amb"]["gap"] if machine is not None else GAP_WITHOUT_MACHINE)
    _check_speed(path, speed)
    kept = np.all([np.isfinite(channels[c]) for c in DISPLACEMENTS], axis=0)   # samples without a dropout
    masked = sum(int((~np.isfinite(channels[c])).sum()) for c in DISPLACEMENTS) if allow_gaps else 0
    meta = {"source": str(path), "masked_samples": masked}
    channels["slip_hz"], meta["slip_from"] = _slip(path, channels, machine)
    meta["probe_offsets_m"] = _remove_offsets(channels, allow_gaps)
    fit = {}
    channels["theta"], meta["angle_from"] = rotor_angle(t, speed, channels.get("keyphasor"), details=fit)
    meta["angle_fit"] = fit["angle_fit"]
    if "keyphasor" in channels:
        channels["keyphasor"] = channels["keyphasor"].astype(np.int8)
    t0 = float(t[0])
    res = Result(t - t0, channels, meta)
    res.meta["t0"] = t0
    if allow_gaps:
        res.meta["mask"] = kept
    return res


def _header_and_body(path, text):
    """The header's column names (checked: present, unique, the required ones there) and the
    sample rows (trailing blank lines dropped, at least one)."""
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise MeasurementError(f"{path}: empty file, expected a header row {','.join(REQUIRED)}")
    header = [h.strip() for h in lines[0].split(",")]
    seen = set()
    for h in header:
        if h in seen:
            raise MeasurementError(f"{path}: row 1: duplicate column {h!r}")
        seen.add(h)
    for c in REQUIRED:
        if c not in header:
            raise MeasurementError(f"{path}: row 1: missing required column {c!r} (header: {','.join(header)})")
    body = lines[1:]
    while body and not body[-1].strip():
        body.pop()
    if not body:
        raise MeasurementError(f"{path}: header only, no samples")
    return header, body


def _check_finite(path, data, names, allow_gaps):
    """Refuse the first value that is not a finite number (rows count from the header's 1);
    with gaps allowed, a displacement's is a dropout, not refused."""
    bad = ~np.isfinite(data)
    if allow_gaps:
        bad[:, [i for i, name in enumerate(names) if name in DISPLACEMENTS]] = False
    if not bad.any():
        return
    r, c = np.argwhere(bad)[0]
    name = names[c]
    hint = "; use --allow-gaps to mask short dropouts" if name in DISPLACEMENTS else ""
    raise MeasurementError(f"{path}: row {r + 2}, column {name!r}: {float(data[r, c])} is not a finite number{hint}")


def _check_time(path, t):
    """At least two samples, time increasing, and one sampling step (within 1%)."""
    n = len(t)
    if n < 2:
        raise MeasurementError(f"{path}: only {n} sample, need a record")
    dt = np.diff(t)
    if np.any(dt <= 0):
        r = int(np.nonzero(dt <= 0)[0][0])
        raise MeasurementError(f"{path}: row {r + 3}, column 't': time {float(t[r + 1]):g} s does not increase "
                               f"(previous {float(t[r]):g} s)")
    step = float(np.median(dt))
    uneven = np.abs(dt - step) > 0.01 * step
    if uneven.any():
        r = int(np.nonzero(uneven)[0][0])
        raise MeasurementError(f"{path}: row {r + 3}, column 't': sampling step {dt[r]:.6g} s differs by more than 1% "
                               f"from the record's {step:.6g} s")


def _check_displacements(path, channels, gap):
    """Every displacement within the bearing gap, m (a file in mm or um fails here)."""
    for c in DISPLACEMENTS:
        v = channels[c]
        big = np.abs(v) > gap
        if big.any():
            r = int(np.nonzero(big)[0][0])
            raise MeasurementError(f"{path}: row {r + 2}, column {c!r}: {float(v[r]):g} is larger than the bearing gap "
                                   f"{gap:g} m; displacements must be in metres")


def _check_speed(path, speed):
    if np.any(speed <= 0):
        r = int(np.nonzero(speed <= 0)[0][0])
        raise MeasurementError(f"{path}: row {r + 2}, column 'speed_rpm': speed {float(speed[r]):g} rpm must be "
                               f"above zero")


def _slip(path, channels, machine):
    """(slip_hz, where it came from): the column, else the machine's slip table at the speed."""
    if "slip_hz" in channels:
        return channels["slip_hz"], "slip_hz column"
    if machine is None:
        raise MeasurementError(f"{path}: no 'slip_hz' column and no machine slip table to take it from")
    from twin.core.slip import slip_hz as table_slip
    return table_slip(machine, channels["speed_rpm"]), "slip table"


def _remove_offsets(channels, allow_gaps):
    """Subtract each displacement channel's mean (the probe offset) in place, and, with gaps
    allowed, set the masked samples to 0; return the offsets, m."""
    offsets = {}
    for c in DISPLACEMENTS:
        v = channels[c]
        offsets[c] = float(np.nanmean(v))
        channels[c] = v - offsets[c]
        if allow_gaps:
            channels[c] = np.where(np.isfinite(channels[c]), channels[c], 0.0)
    return offsets


def _parse(path, body, ncol, cols) -> np.ndarray:
    """Numbers of the wanted columns; on any bad field, name its row and column."""
    use = list(cols.values())
    try:
        arr = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", usecols=use, ndmin=2, dtype=float)
        if arr.shape[0] == len(body):
            return arr
    except ValueError:
        pass
    names = list(cols)
    for r, line in enumerate(body):
        fields = line.split(",")
        if len(fields) != ncol:
            raise MeasurementError(f"{path}: row {r + 2}: {len(fields)} fields, the header has {ncol}")
        for name, i in zip(names, use):
            try:
                float(fields[i])
            except ValueError:
                raise MeasurementError(f"{path}: row {r + 2}, column {name!r}: {fields[i].strip()!r} is not a number") from None
    raise MeasurementError(f"{path}: cannot parse the samples")


#: a straight line (or a ramp's polynomial) through the keyphasor crossings is kept unless
#: its crossing-time residuals exceed the sampling quantisation (h^2/12 each): their sum of
#: squares over h^2/12 must pass both this ratio to the degrees of freedom and this many
#: standard deviations of a sum of uniform errors (sqrt(0.8 dof)). Quantisation alone
#: leaves at most 1.28-1.33 from 50 crossings up (the slow sawtooth of a period just off
#: a whole number of samples; measured over periods and phases), up to 1.7 for a handful,
#: which the second bound covers; 0 of 792 steady records of random speeds, rates and
#: lengths went past 1.39.
QUANTISATION_RATIO = 1.5
QUANTISATION_Z = 5.0


def rotor_angle(t, speed_rpm, keyphasor=None, details: dict | None = None):
    """Rotor angle theta(t), rad, and how it was found.

    With a keyphasor: the crossing times t_k = t[pulse k] - dt/2 are regressed on the
    revolution number k (a line at steady speed, a polynomial for a ramp), so no single
    sample's timing decides the phase. When that regression leaves crossing-time residuals
    beyond the sampling quantisation (a wandering speed; see ``beyond_quantisation``), theta
    instead passes through every crossing as a smoothing spline of the revolution count
    whose residual at the crossings is the quantisation's own (h^2/12 per crossing time),
    so it follows the wander and not the quantisation (``smooth_count``). Without a
    keyphasor, the speed column is integrated and theta(0) = 0, so 1X phases are not
    referenced to the mark. ``details``, if given, receives how the angle was fitted
    (``angle_fit``) and the crossings' residual ratio."""
    t = np.asarray(t, float)
    dt = float(np.median(np.diff(t)))
    w = np.asarray(speed_rpm, float) * math.pi / 30
    details = {} if details is None else details
    if keyphasor is not None:
        idx = np.nonzero(np.asarray(keyphasor) > 0.5)[0]
        if len(idx) >= 3:
            tk = t[idx] - 0.5 * dt
            # number the revolutions pulse to pulse: the speed column's angle over each
            # interval, rounded, so a doubled (0) or missed (2) pulse cannot shift the count
            th_sp = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])
            inc = np.round(np.diff(np.interp(tk, t, th_sp)) / (2 * math.pi))
            k = np.concatenate([[0.0], np.cumsum(inc)])
            keep = np.concatenate([[True], inc > 0])
            tk, k = tk[keep], k[keep]
            steady = np.ptp(w) < 1e-3 * np.mean(w)
            deg = 1 if steady else min(5, max(2, len(tk) // 10))   # a ramp: at least constant acceleration
            # revolution count as a polynomial of time, then theta = 2 pi count
            sc = (t[-1] - t[0]) or 1.0
            coef = np.polynomial.polynomial.polyfit((tk - t[0]) / sc, k, deg)
            count = np.polynomial.polynomial.polyval((t - t[0]) / sc, coef)
            ratio, dof = crossing_residuals(tk, k, t[0], sc, coef, dt)
            details.update(angle_fit="line" if deg == 1 else f"polynomial of degree {deg}",
                           crossing_residual_ratio=ratio)
            if beyond_quantisation(ratio, dof):
                smooth = smooth_count(tk, k, t[0], sc, coef, dt, t)
                if smooth is not None:
                    count = smooth
                    details["angle_fit"] = "smoothing spline through the crossings (the speed wanders)"
            return 2 * math.pi * count, "keyphasor"
    details.update(angle_fit="speed column")
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])
    return theta, "speed column (no keyphasor: phases not referenced)"


def _count_rate(tk, t0, sc, coef):
    """d count / dt of the polynomial count at tk, revolutions per second."""
    return np.polynomial.polynomial.polyval((tk - t0) / sc, np.polynomial.polynomial.polyder(coef)) / sc


def crossing_residuals(tk, k, t0, sc, coef, h) -> tuple[float, int]:
    """(sum of the squared crossing-time residuals of the polynomial count, over h^2/12 and
    per degree of freedom; the degrees of freedom). A count residual r is a time residual
    r / (d count / dt)."""
    dof = len(tk) - len(coef)
    if dof < 1:
        return 0.0, 0
    r_time = (k - np.polynomial.polynomial.polyval((tk - t0) / sc, coef)) / _count_rate(tk, t0, sc, coef)
    return float(np.sum(r_time ** 2) / (h * h / 12) / dof), dof


def beyond_quantisation(ratio: float, dof: int) -> bool:
    """Whether crossing-time residuals of ``ratio`` (per degree of freedom, in units of the
    quantisation variance h^2/12) over ``dof`` degrees of freedom are more than the
    sampling quantisation leaves: above QUANTISATION_RATIO (what its deterministic
    patterns reach) and QUANTISATION_Z standard deviations above 1 (a sum of uniform
    errors has variance 0.8 per term in these units)."""
    if dof < 3:
        return False
    return ratio > QUANTISATION_RATIO and ratio > 1.0 + QUANTISATION_Z * math.sqrt(0.8 / dof)


def smooth_count(tk, k, t0, sc, coef, h, t):
    """The revolution count at times ``t`` through the crossings (tk, k): the polynomial
    count plus a cubic smoothing spline of what it leaves at the crossings, its smoothing
    chosen so that the weighted residual at the crossings is the quantisation's (each
    crossing time uniform within a sample: variance h^2/12, a count variance of
    (rate h)^2/12), not less: the quantisation is noise, not signal. Linear beyond the
    first and last crossings; monotone (a non-increasing count falls back to a monotone
    cubic through the smoothed crossings). None when the spline cannot be made."""
    from scipy.interpolate import PchipInterpolator, make_smoothing_spline
    from scipy.optimize import brentq

    n = len(tk)
    if n < 5:
        return None
    rate = _count_rate(tk, t0, sc, coef)
    y = k - np.polynomial.polynomial.polyval((tk - t0) / sc, coef)
    wt = 12.0 / (rate * h) ** 2                # 1 / count variance of each crossing
    u = (tk - t0) / sc

    def chi(log_lam):
        spl = make_smoothing_spline(u, y, w=wt, lam=math.exp(log_lam))
        return float(np.sum(wt * (y - spl(u)) ** 2)) - n

    lo, hi = -40.0, 40.0
    try:
        if chi(hi) <= 0:          # even the smoothest fit is within the quantisation
            return None
        if chi(lo) >= 0:
            return None
        log_lam = brentq(chi, lo, hi, xtol=1e-3)
        spl = make_smoothing_spline(u, y, w=wt, lam=math.exp(log_lam))
    except (ValueError, np.linalg.LinAlgError):
        return None
    ut = (t - t0) / sc
    g = spl(np.clip(ut, u[0], u[-1]))
    d = spl.derivative()
    g = np.where(ut < u[0], g + d(u[0]) * (ut - u[0]), g)
    g = np.where(ut > u[-1], g + d(u[-1]) * (ut - u[-1]), g)
    count = np.polynomial.polynomial.polyval(ut, coef) + g
    if np.all(np.diff(count) > 0):
        return count
    smoothed = np.polynomial.polynomial.polyval(u, coef) + spl(u)
    if not np.all(np.diff(smoothed) > 0):
        return None
    mono = PchipInterpolator(tk, smoothed, extrapolate=True)
    return mono(t)


# writing ----------------------------------------------------------------------------
def csv_chunks(res: Result, rows: int = 20000):
    """The measurement-format CSV of a result (t from 0), in chunks of ``rows`` lines."""
    yield b"t,x1,y1,x2,y2,speed_rpm,slip_hz,keyphasor\n"
    t0 = res.t[0] if len(res.t) else 0.0
    fmt = "%.6f,%.6e,%.6e,%.6e,%.6e,%.3f,%.4f,%d"
    for i in range(0, len(res.t), rows):
        sl = slice(i, i + rows)
        arr = np.column_stack([res.t[sl] - t0] + [res[c][sl] for c in DISPLACEMENTS]
                              + [res["speed_rpm"][sl], res["slip_hz"][sl]])
        kp = res["keyphasor"][sl].astype(int).tolist()
        yield "".join(fmt % (*row, k) + "\n" for row, k in zip(arr.tolist(), kp)).encode()


def to_csv_bytes(res: Result) -> bytes:
    """The measurement-format CSV of a result (t from 0)."""
    return b"".join(csv_chunks(res))


def write(res: Result, path, sidecar: dict | None = None) -> None:
    """Write ``res`` as a measurement file (gzip when the name ends in .gz), atomically.
    ``sidecar``: a description written as JSON beside it (name.json), like the examples'."""
    path = Path(path)
    atomic_write(path, csv_chunks(res), gzip_level=6 if path.suffix == ".gz" else None)
    if sidecar is not None:
        atomic_write_bytes(sidecar_path(path), (json.dumps(sidecar, indent=1, sort_keys=True) + "\n").encode())


def sidecar_path(path) -> Path:
    path = Path(path)
    name = path.name
    for suf in (".csv.gz", ".csv", ".gz"):
        if name.endswith(suf):
            name = name[: -len(suf)]
            break
    return path.with_name(name + ".json")
