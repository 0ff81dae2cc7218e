"""Rerun recording of ``twin identify``: per injected axis the measured responses against the
model's, as Bode plots, before and after the update.

Entity paths (stable: scripts and tests read them), on the sequence timeline
``frequency_mhz`` (the measured lines, in whole mHz):
  /identify/{axis}/{S|P}/magnitude_db/{measured,model,updated}   |H| in dB (S: the sensitivity; P: the plant, dB re 1 V/A)
  /identify/{axis}/{S|P}/phase_deg/{measured,model,updated}      the phase, degrees
  /identify/{axis}/{S|P}/band_db/{upper,lower}                   the measurement's 95% band on |H|
  /identify/{axis}/coherence/{x1|y1|x2|y2, i_b1x|...}              the injected axis' probe's and coil's coherence (0-1)
  /identify/zones/{A_B,B_C,C_D}                                  the ISO 14839-3 zone limits on |S|
  /identify/summary                                              the report's text
"""
from __future__ import annotations

import numpy as np

from twin.core.result import CURRENTS, DISPLACEMENTS
from twin.io.plots_amb import ZONE_LINES, series
from twin.io.recording import Recording

KIND_COLOURS = {"measured": (20, 20, 20), "model": (31, 119, 180), "updated": (214, 39, 40)}
BAND_COLOUR = (150, 150, 150)
TIMELINE = "frequency_mhz"


def _db(values) -> np.ndarray:
    return 20 * np.log10(np.maximum(np.abs(values), 1e-300))


def _log_function(R: Recording, root: str, held, kind: str) -> None:
    """One function (a report's Held) of one kind: its magnitude and phase at the lines."""
    index = np.round(1000 * held.f_hz).astype(np.int64)
    values = held.measured if kind == "measured" else held.model
    colour, points = KIND_COLOURS[kind], kind == "measured"
    series(R, f"{root}/magnitude_db/{kind}", TIMELINE, index, _db(values), colour, f"|{held.name}| {kind} (dB)", points)
    series(R, f"{root}/phase_deg/{kind}", TIMELINE, index, np.degrees(np.unwrap(np.angle(values))), colour,
           f"phase {held.name} {kind} (deg)", points)
    if kind == "measured":
        magnitude = np.abs(held.measured)
        for side, sign in (("upper", 1), ("lower", -1)):
            series(R, f"{root}/band_db/{side}", TIMELINE, index, _db(np.maximum(magnitude + sign * held.band,
                                                                               1e-3 * magnitude)),
                   BAND_COLOUR, f"95% band, {side}")


def _log_coherence(R: Recording, root_axis: str, measured) -> None:
    """The coherence of the injected axis' own probe and coil (the channels S and P are read from)."""
    index = np.round(1000 * measured.f_hz).astype(np.int64)
    own = [(DISPLACEMENTS[measured.axis], measured.axis)]
    if measured.currents is not None:
        own.append((CURRENTS[measured.axis], 4 + measured.axis))
    for (name, k), colour in zip(own, (KIND_COLOURS["measured"], BAND_COLOUR)):
        series(R, f"{root_axis}/coherence/{name}", TIMELINE, index, measured.coherence[:, k], colour,
               f"coherence {name}", True)


def save_identification(result, path) -> None:
    """The Bode plots of each injected axis' functions (measured, the file's model, the updated
    model), the ISO 14839-3 zone limits under the sensitivities, and the report's text."""
    R = Recording("identify", path)
    try:
        import rerun.blueprint as rrb
        rr = R.rr
        views = []
        updated = {(a.measured.source, a.measured.axis_name): a for a in result.updated_axes}
        top = 1
        for a in result.axes:
            root_axis = f"/identify/{a.measured.axis_name}"
            for held in a.held():
                root = f"{root_axis}/{held.name}"
                _log_function(R, root, held, "measured")
                _log_function(R, root, held, "model")
                after = updated.get((a.measured.source, a.measured.axis_name))
                if after is not None:
                    _log_function(R, root, next(h for h in after.held() if h.name == held.name), "updated")
                top = max(top, int(round(1000 * held.f_hz[-1])))
                zones = ["/identify/zones/**"] if held.name == "S" else []
                views.append(rrb.TimeSeriesView(name=f"{a.measured.axis_name}: |{held.name}| (dB)", origin=root,
                                                contents=[f"{root}/magnitude_db/**", f"{root}/band_db/**", *zones]))
                views.append(rrb.TimeSeriesView(name=f"{a.measured.axis_name}: phase {held.name} (deg)",
                                                origin=root, contents=[f"{root}/phase_deg/**"]))
            _log_coherence(R, root_axis, a.measured)
            views.append(rrb.TimeSeriesView(name=f"{a.measured.axis_name}: coherence", origin=f"{root_axis}/coherence"))
        for name, limit, colour in ZONE_LINES:
            series(R, f"/identify/zones/{name}", TIMELINE, [0, top], [20 * np.log10(limit)] * 2, colour,
                   f"zone {name.replace('_', '/')}: |S| = {limit:g} ({20 * np.log10(limit):.1f} dB)")
        R.static("/identify/summary", rr.TextDocument(result.format()))
        R.close(rrb.Blueprint(rrb.Vertical(rrb.Grid(*views), rrb.TextDocumentView(name="identify",
                                                                                   origin="/identify/summary"),
                                           row_shares=[3, 1]), collapse_panels=True))
    except BaseException:
        R.abort()
        raise
