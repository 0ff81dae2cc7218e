"""Rerun recordings of the AMB engineer's plots: the sensitivity functions (``twin stability``)
and the Campbell diagram (``twin campbell``).

Entity paths (stable: scripts and tests read them):
  /sensitivity/{b1x,b1y,b2x,b2y}/magnitude_db   |S| in dB on timeline ``frequency_hz`` (whole Hz)
  /sensitivity/{axis}/peak                      the peak, a marker at its whole Hz
  /sensitivity/zones/{A_B,B_C,C_D}              the ISO 14839-3 zone limits, 9.5, 12 and 14 dB
  /sensitivity/summary                          the report's text
  /campbell/frequency/{track}                   damped natural frequency, Hz, on timeline ``speed_rpm`` (whole rpm)
  /campbell/frequency/one_x                     the 1X line, Hz
  /campbell/frequency/critical                  the critical speeds, markers on the 1X line
  /campbell/damping/{track}                     the damping ratio
  /campbell/summary                             the report's text
"""
from __future__ import annotations

import numpy as np

from twin.io.recording import VARIANT_COLOURS, Recording

AXIS_COLOURS = {"b1x": (31, 119, 180), "b1y": (255, 127, 14), "b2x": (44, 160, 44), "b2y": (214, 39, 40)}
ZONE_LINES = (("A_B", 3.0, (44, 160, 44)), ("B_C", 4.0, (255, 187, 0)), ("C_D", 5.0, (214, 39, 40)))
ONE_X_COLOUR = (60, 60, 60)


def series(R: Recording, entity, timeline, index, values, colour, name, points=False):
    rr = R.rr
    style = (rr.SeriesPoints(colors=[colour], names=[name], marker_sizes=[6.0]) if points
             else rr.SeriesLines(colors=[colour], names=[name]))
    R.rec.log(entity, style, static=True)
    R.rec.send_columns(entity, indexes=[rr.TimeColumn(timeline, sequence=np.asarray(index, np.int64))],
                       columns=rr.Scalars.columns(scalars=np.asarray(values, float)))


def _x_axis(rrb, lo: int, hi: int):
    """A plot's horizontal axis over [lo, hi] of its sequence timeline."""
    return rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.absolute(seq=int(lo)),
                                                 end=rrb.TimeRangeBoundary.absolute(seq=int(hi))))


def plot_range_hz(report) -> int:
    """The whole Hz the sensitivity plot spans: at least 200, three times the highest peak."""
    top = max([200.0] + [3 * m.peak_hz for m in report.axes.values()])
    return int(min(top, report.f_hz[-1]))


def save_stability(report, path) -> None:
    """|S| in dB of each axis against frequency (whole Hz) with the ISO 14839-3 zone limits,
    the peaks marked, and the report's text."""
    R = Recording("stability", path)
    try:
        import rerun.blueprint as rrb
        rr = R.rr
        hz = np.arange(1, plot_range_hz(report) + 1)
        logf = np.log(report.f_hz)
        for k, (axis, m) in enumerate(report.axes.items()):
            mag = np.exp(np.interp(np.log(hz), logf, np.log(np.abs(report.S[k]))))
            series(R, f"/sensitivity/{axis}/magnitude_db", "frequency_hz", hz, 20 * np.log10(mag),
                    AXIS_COLOURS[axis], f"|S| {axis} (dB)")
            series(R, f"/sensitivity/{axis}/peak", "frequency_hz", [round(m.peak_hz)], [m.sensitivity_peak_db],
                    AXIS_COLOURS[axis], f"peak {axis}: {m.sensitivity_peak:.2f} at {m.peak_hz:.1f} Hz, zone {m.zone}",
                    points=True)
        for name, limit, colour in ZONE_LINES:
            series(R, f"/sensitivity/zones/{name}", "frequency_hz", hz[[0, -1]], [20 * np.log10(limit)] * 2,
                    colour, f"zone {name.replace('_', '/')}: |S| = {limit:g} ({20 * np.log10(limit):.1f} dB)")
        R.static("/sensitivity/summary", rr.TextDocument(report.format()))
        R.close(rrb.Blueprint(rrb.Vertical(
            rrb.TimeSeriesView(name="sensitivity |S| (dB) against frequency (Hz), ISO 14839-3 zones",
                               origin="/sensitivity", contents=["/sensitivity/**"],
                               plot_legend=rrb.Corner2D.RightTop, axis_x=_x_axis(rrb, 0, hz[-1])),
            rrb.TextDocumentView(name="stability", origin="/sensitivity/summary"), row_shares=[3, 2]),
            collapse_panels=True))
    except BaseException:
        R.abort()
        raise


def save_campbell(report, path) -> None:
    """The Campbell diagram: each mode's damped natural frequency against speed (whole rpm),
    the 1X line and the critical speeds on it; the damping ratios beside; the report's text."""
    R = Recording("campbell", path)
    try:
        import rerun.blueprint as rrb
        rr = R.rr
        rpm = np.round(report.rpm).astype(np.int64)
        for k, track in enumerate(report.tracks):
            colour = VARIANT_COLOURS[k % len(VARIANT_COLOURS)]
            key = track.name.replace(" ", "_")
            series(R, f"/campbell/frequency/{key}", "speed_rpm", rpm, track.freq_hz, colour, f"{track.name} (Hz)")
            series(R, f"/campbell/damping/{key}", "speed_rpm", rpm, track.zeta, colour, f"{track.name} damping")
        series(R, "/campbell/frequency/one_x", "speed_rpm", rpm, report.rpm / 60.0, ONE_X_COLOUR, "1X (Hz)")
        if report.critical_speeds:
            crit = report.critical_speeds
            series(R, "/campbell/frequency/critical", "speed_rpm", [round(c.rpm) for c in crit], [c.freq_hz for c in crit],
                    (214, 39, 40), "critical speeds", points=True)
        R.static("/campbell/summary", rr.TextDocument(report.format()))
        R.close(rrb.Blueprint(rrb.Horizontal(
            rrb.Vertical(rrb.TimeSeriesView(name="Campbell: damped natural frequency (Hz) against speed (rpm)",
                                            origin="/campbell/frequency", plot_legend=rrb.Corner2D.RightBottom,
                                            axis_x=_x_axis(rrb, rpm[0], rpm[-1])),
                         rrb.TimeSeriesView(name="damping ratio against speed (rpm)", origin="/campbell/damping",
                                            axis_x=_x_axis(rrb, rpm[0], rpm[-1])),
                         row_shares=[3, 2]),
            rrb.TextDocumentView(name="Campbell", origin="/campbell/summary"), column_shares=[3, 2]),
            collapse_panels=True))
    except BaseException:
        R.abort()
        raise
