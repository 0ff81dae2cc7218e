"""Rerun recordings of runs, comparisons and diagnoses.

Rerun is imported only here, and only when a recording is asked for. Everything is
logged in bulk with ``send_columns``. A saved recording is written to a temporary name
and renamed when complete, so a killed run never leaves a truncated file behind.

Entity paths (stable: scripts and tests read them), displacements in um:
  /signals/{x1,y1,x2,y2}/{measured,model,residual}   time series on timeline ``time`` (s)
  /signals/{ch}/variants/{name}                     diagnose: each model variant
  /orbit/plane{1,2}/{measured,model}[_1x]            one line strip per revolution window
  /orbit/plane{1,2}/{measured,model}_keyphasor       the keyphasor dot on each orbit
  /envelope/{ch}/{measured,model}                    once-per-revolution peak-to-peak
  /spectrum/plane{1,2}/{measured,model,residual}     full spectrum of x + j y (Hz, dB re 1 um)
  /spectrum/plane{1,2}/peaks                         labelled peaks (1X, f + f_slip, ...)
  /operating/speed_rpm, /operating/slip_hz
  /error/nrmse                                       diagnose: NRMSE by variant (timeline ``variant``)
  /error/nrmse_by_variant                            the same as a bar chart
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from twin.analysis import signals as analysis
from twin.analysis.signals import CHANNELS

UM_PER_M = 1e6
COLOURS = {"measured": (31, 119, 180), "model": (255, 127, 14), "residual": (214, 39, 40)}
VARIANT_COLOURS = [(44, 160, 44), (148, 103, 189), (140, 86, 75), (227, 119, 194), (127, 127, 127)]
SPECTRUM_SPAN = 4.0     # show the full spectrum out to +- this many shaft orders
ORBIT_REVS = 2          # revolutions per orbit strip


def available() -> bool:
    try:
        import rerun  # noqa: F401
        return True
    except ImportError:
        return False


def _rr():
    import rerun as rr
    import rerun.blueprint as rrb
    return rr, rrb


class Recording:
    """A recording stream that saves to ``path`` (file sink, renamed when complete) or
    streams to a viewer at ``url``."""

    def __init__(self, name: str, path=None, url: str | None = None):
        rr, _ = _rr()
        self.rr = rr
        self.path = Path(path) if path is not None else None
        self.rec = rr.RecordingStream(f"twin_{name}", recording_id=f"twin-{name}", send_properties=False)
        if self.path is not None:
            from twin.core.files import temporary_beside
            fd, tmp = temporary_beside(self.path)
            os.close(fd)
            self.tmp = Path(tmp)
            self.rec.save(str(self.tmp))
        elif url is not None:
            self.rec.connect_grpc(url)
        else:
            raise ValueError("a recording needs a path or a viewer url")

    def scalars(self, entity, t, values, colour=None, name=None):
        rr = self.rr
        if colour is not None:
            self.rec.log(entity, rr.SeriesLines(colors=[colour], names=[name or entity.rsplit("/", 1)[-1]]),
                         static=True)
        self.rec.send_columns(entity, indexes=[rr.TimeColumn("time", duration=np.asarray(t, float))],
                              columns=rr.Scalars.columns(scalars=np.asarray(values, float)))

    def strips(self, entity, t, strips, colour, radius=0.15):
        rr = self.rr
        self.rec.send_columns(entity, indexes=[rr.TimeColumn("time", duration=np.asarray(t, float))],
                              columns=rr.LineStrips2D.columns(strips=[[s] for s in strips]))
        self.rec.log(entity, rr.LineStrips2D.from_fields(colors=[colour], radii=[radius]), static=True)

    def points(self, entity, t, xy, colour, radius=1.0):
        rr = self.rr
        self.rec.send_columns(entity, indexes=[rr.TimeColumn("time", duration=np.asarray(t, float))],
                              columns=rr.Points2D.columns(positions=np.asarray(xy, float)))
        self.rec.log(entity, rr.Points2D.from_fields(colors=[colour], radii=[radius]), static=True)

    def static(self, entity, archetype):
        self.rec.log(entity, archetype, static=True)

    def close(self, blueprint=None):
        if blueprint is not None:
            self.rec.send_blueprint(blueprint)
        self.rec.flush()
        self.rec.disconnect()
        if self.path is not None:
            os.replace(self.tmp, self.path)

    def abort(self):
        try:
            self.rec.disconnect()
        finally:
            if self.path is not None and self.tmp.exists():
                self.tmp.unlink()


# pieces ----------------------------------------------------------------------------------
def _revolution_windows(theta, revs=ORBIT_REVS):
    k = analysis.revolutions(theta, revs).astype(int)
    edges = np.concatenate([[0], np.nonzero(np.diff(k))[0] + 1, [len(theta)]])
    return [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b - a > 3]


def log_signals(R: Recording, t, signals: np.ndarray, kind: str):
    for i, c in enumerate(CHANNELS):
        R.scalars(f"/signals/{c}/{kind}", t, signals[i] * UM_PER_M, COLOURS.get(kind), f"{c} {kind} (um)")


def log_orbits(R: Recording, t, signals: np.ndarray, theta, kind: str):
    """Raw and 1X-filtered orbits per revolution window, with the keyphasor dot."""
    wins = _revolution_windows(theta)
    if not wins:
        return
    colour = COLOURS.get(kind, (100, 100, 100))
    X1 = [analysis.one_x(signals[i], theta) for i in range(4)]
    for p, (a, b) in ((1, (0, 1)), (2, (2, 3))):
        tm = [t[s] for s, _ in wins]
        raw = [np.column_stack([signals[a][s:e], -signals[b][s:e]]) * UM_PER_M for s, e in wins]
        fx = [np.column_stack([np.real(X1[a] * np.exp(1j * theta[s:e])),
                               -np.real(X1[b] * np.exp(1j * theta[s:e]))]) * UM_PER_M for s, e in wins]
        R.strips(f"/orbit/plane{p}/{kind}", tm, raw, colour)
        R.strips(f"/orbit/plane{p}/{kind}_1x", tm, fx, tuple(int(0.5 * c + 127) for c in colour), radius=0.25)
        # keyphasor dot: where the rotor is as the mark passes the x probes (first sample of each window)
        R.points(f"/orbit/plane{p}/{kind}_keyphasor", tm, np.array([r[0] for r in raw]), colour, radius=1.2)


def log_envelope(R: Recording, t, signals: np.ndarray, theta, kind: str):
    wins = _revolution_windows(theta, revs=1)
    if not wins:
        return
    tm = np.array([0.5 * (t[s] + t[e - 1]) for s, e in wins])
    for i, c in enumerate(CHANNELS):
        pp = np.array([np.ptp(signals[i][s:e]) for s, e in wins]) * UM_PER_M
        R.scalars(f"/envelope/{c}/{kind}", tm, pp, COLOURS.get(kind), f"{c} {kind} pk-pk (um)")


def log_spectrum(R: Recording, signals: np.ndarray, fs: float, f_rot: float, f_slip: float, kind: str, peaks=False):
    rr = R.rr
    span = SPECTRUM_SPAN * f_rot
    for p, (a, b) in ((1, (0, 1)), (2, (2, 3))):
        f, A = analysis.full_spectrum(signals[a], signals[b], fs, pad=2)
        m = np.abs(f) <= span
        f, A = f[m], A[m] * UM_PER_M
        step = max(1, len(f) // 20000)
        db = 20 * np.log10(np.maximum(A, 1e-4))          # dB re 1 um; screen y points down
        R.static(f"/spectrum/plane{p}/{kind}",
                 rr.LineStrips2D([np.column_stack([f[::step], -db[::step]])], colors=[COLOURS.get(kind)],
                                 radii=[0.1]))
        if peaks:
            lines = analysis.spectral_lines(f, A, n=6, min_sep_hz=0.05)
            labels = [analysis.label_frequency(fr, f_rot, f_slip, 0.05) or f"{fr:.2f} Hz" for fr, _ in lines]
            R.static(f"/spectrum/plane{p}/peaks",
                     rr.Points2D([(fr, -20 * np.log10(max(amp, 1e-4))) for fr, amp in lines], labels=[f"{l} {amp:.2f} um" for l, (_, amp)
                                                                             in zip(labels, lines)],
                                 colors=[COLOURS.get(kind)], radii=[0.3], show_labels=True))


def log_operating(R: Recording, t, res):
    R.scalars("/operating/speed_rpm", t, res["speed_rpm"], (44, 160, 44), "speed (rpm)")
    R.scalars("/operating/slip_hz", t, res["slip_hz"], (148, 103, 189), "slip (Hz)")


def blueprint(kinds=("measured", "model", "residual"), with_error=False):
    _, rrb = _rr()
    main = rrb.Vertical(*[rrb.TimeSeriesView(name=f"{c} (um)", origin=f"/signals/{c}",
                                             contents=[f"/signals/{c}/{k}" for k in kinds])
                          for c in CHANNELS], name="measured, model, residual")
    if with_error:
        variants = rrb.Vertical(*[rrb.TimeSeriesView(name=f"{c}: model variants (um)", origin=f"/signals/{c}",
                                                     contents=[f"/signals/{c}/measured", f"/signals/{c}/variants/**"])
                                  for c in CHANNELS], name="model variants")
        signals = rrb.Tabs(main, variants)
    else:
        signals = main
    orbits = rrb.Horizontal(rrb.Spatial2DView(name="orbit plane 1 (um)", origin="/orbit/plane1"),
                            rrb.Spatial2DView(name="orbit plane 2 (um)", origin="/orbit/plane2"))
    right = [orbits,
             rrb.TimeSeriesView(name="envelope pk-pk (um)", origin="/envelope"),
             rrb.Horizontal(rrb.Spatial2DView(name="full spectrum plane 1 (Hz, dB re 1 um)", origin="/spectrum/plane1"),
                            rrb.Spatial2DView(name="full spectrum plane 2 (Hz, dB re 1 um)", origin="/spectrum/plane2")),
             rrb.Horizontal(rrb.TimeSeriesView(name="speed (rpm)", origin="/operating/speed_rpm"),
                            rrb.TimeSeriesView(name="slip (Hz)", origin="/operating/slip_hz"))]
    if with_error:
        right.append(rrb.BarChartView(name="NRMSE by model variant (baseline first)", origin="/error/nrmse_by_variant"))
    return rrb.Blueprint(rrb.Horizontal(signals, rrb.Vertical(*right, row_shares=[3, 2, 3, 2] + ([2] if with_error else [])),
                                        column_shares=[2, 3]),
                         collapse_panels=True)


# whole recordings ---------------------------------------------------------------------------
def _frequencies(res):
    from twin.analysis.compare import frequencies
    return frequencies(res)


def save_simulation(res, path, machine=None, url=None):
    """A simulation alone: /signals/*/model, orbits, envelope, spectrum, operating point."""
    R = Recording("simulate", path, url)
    try:
        write_simulation(R, res)
        R.close(blueprint(kinds=("model",)))
    except BaseException:
        R.abort()
        raise


def write_simulation(R, res, t_offset: float = 0.0):
    signals = res.displacements()
    t = res.t + t_offset
    log_signals(R, t, signals, "model")
    log_orbits(R, t, signals, res["theta"], "model")
    log_envelope(R, t, signals, res["theta"], "model")
    log_operating(R, t, res)


class Streamer:
    """Streams a running simulation to a viewer block by block: signals, envelope,
    orbits and operating point of each new block as it is computed. A viewer that stops
    answering ends the streaming, not the run: ``error`` then says what happened."""

    def __init__(self, url: str):
        self.url, self.error = url, ""
        self.R = Recording("simulate", url=url)
        self.R.rec.send_blueprint(blueprint(kinds=("model",)))

    def __call__(self, res, i0: int, i1: int):
        if self.error:
            return
        part = res.slice(res.t[i0], res.t[i1 - 1] + 0.5 / res.fs)
        try:
            write_simulation(self.R, part)
            self.R.rec.flush(timeout_sec=STREAM_TIMEOUT_S)
        except RuntimeError as e:          # the gRPC sink gave up: keep running, say so at the end
            self.error = (f"the viewer at {self.url} stopped answering at t = {res.t[i0]:.2f} s "
                          f"({str(e).splitlines()[0] if str(e) else type(e).__name__})")

    def close(self):
        try:
            if not self.error:
                self.R.rec.flush(timeout_sec=STREAM_TIMEOUT_S)
        except RuntimeError as e:
            self.error = f"the viewer at {self.url} did not take the last block ({str(e).splitlines()[0]})"
        finally:
            self.R.rec.disconnect()


STREAM_TIMEOUT_S = 10.0   # s a block may wait for the viewer


def check_viewer(url: str, timeout_s: float = 2.0) -> None:
    """Refuse (UsageError, one line) a viewer URL where nothing listens, before a run."""
    import socket
    from urllib.parse import urlsplit

    from twin.core.errors import UsageError

    parts = urlsplit(url.removeprefix("rerun+"))
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise UsageError(f"--connect {url}: expected a Rerun viewer URL such as {DEFAULT_URL}")
    port = parts.port or (443 if parts.scheme == "https" else 9876)
    try:
        with socket.create_connection((parts.hostname, port), timeout=timeout_s):
            pass
    except OSError as e:
        raise UsageError(f"--connect {url}: no Rerun viewer is listening at {parts.hostname}:{port} "
                         f"({e.strerror or e}); start one with 'rerun', or leave out --connect") from None


DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"


def save_compare(meas, comparison, path, url=None):
    """Measured against the model of a twin.analysis.compare.Comparison: signals with
    residual, orbits, envelopes, spectra."""
    R = Recording("compare", path, url)
    try:
        _write_compare(R, meas, comparison.model.displacements())
        R.close(blueprint())
    except BaseException:
        R.abort()
        raise


def _raw_measured(meas) -> np.ndarray:
    """The measured channels as in the file (probe offsets put back)."""
    off = meas.meta.get("probe_offsets_m", {})
    return np.vstack([meas[c] + off.get(c, 0.0) for c in CHANNELS])


def _write_compare(R, meas, model):
    t, th = meas.t + meas.meta.get("t0", 0.0), meas["theta"]
    m = meas.displacements()
    resid = (m - m.mean(1, keepdims=True)) - (model - model.mean(1, keepdims=True))
    f_rot, f_slip = _frequencies(meas)
    log_signals(R, t, _raw_measured(meas), "measured")
    log_signals(R, t, model, "model")
    log_signals(R, t, resid, "residual")
    for kind, s in (("measured", m), ("model", model)):
        log_orbits(R, t, s, th, kind)
        log_envelope(R, t, s, th, kind)
    for kind, s in (("measured", m), ("model", model), ("residual", resid)):
        log_spectrum(R, s, meas.fs, f_rot, f_slip, kind, peaks=kind == "measured")
    log_operating(R, t, meas)


def save_diagnosis(meas, diagnosis, path, url=None):
    """Measured against each model variant of a twin.analysis.diagnosis.Diagnosis (baseline,
    then each candidate), with /error/nrmse by variant: scrubbing the ``variant`` timeline
    shows the error falling."""
    from twin.analysis.diagnosis import variant_signals

    rr = _rr()[0]
    R = Recording("diagnose", path, url)
    try:
        variants = variant_signals(diagnosis)
        t = meas.t + meas.meta.get("t0", 0.0)
        best_name = diagnosis.verdict[0] if diagnosis.verdict else "baseline"
        best = dict(variants)[best_name]
        _write_compare(R, meas, best)
        for k, (name, signals) in enumerate(variants):
            col = VARIANT_COLOURS[k % len(VARIANT_COLOURS)]
            for i, c in enumerate(CHANNELS):
                R.scalars(f"/signals/{c}/variants/{name}", t, signals[i] * UM_PER_M, col, f"{c} model: {name} (um)")
        nrmse = [diagnosis.nrmse] + [diagnosis.candidate(n).nrmse for n, _ in variants[1:]]
        R.rec.log("/error/nrmse", rr.SeriesLines(colors=[(214, 39, 40)], names=["NRMSE"]), static=True)
        R.rec.send_columns("/error/nrmse", indexes=[rr.TimeColumn("variant", sequence=np.arange(len(nrmse)))],
                           columns=rr.Scalars.columns(scalars=np.array(nrmse)))
        R.static("/error/nrmse_by_variant", rr.BarChart(np.array(nrmse)))
        R.static("/error/variants", rr.TextDocument(
            "\n".join(f"{k}: {n}  NRMSE {v:.4f}" for k, ((n, _), v) in enumerate(zip(variants, nrmse)))))
        R.close(blueprint(with_error=True))
    except BaseException:
        R.abort()
        raise


def screenshot(rrd_path, png_path, port: int = 9877, settle_s: float = 3.0) -> None:
    """Open a saved recording in a headless Rerun viewer and save a screenshot (PNG).

    Needs a Vulkan adapter; on a machine without a GPU, Mesa's software renderer
    lavapipe (Debian: mesa-vulkan-drivers) serves."""
    import time
    from rerun.experimental import ViewerClient

    v = ViewerClient.spawn(headless=True, port=port, hide_welcome_screen=True)
    try:
        v.open([str(Path(rrd_path).resolve())])
        time.sleep(settle_s)
        v.save_screenshot(str(Path(png_path).resolve()))
    finally:
        v.quit()


def save_bode(report, path):
    """Bode plots of a twin.analysis.bode.Bode: /bode/{ch}/amplitude_pkpk_um and
    /bode/{ch}/phase_lag_deg on the timeline ``speed_rpm`` (whole rpm), and /bode/{ch}/polar
    (the 1X phasor's path, um)."""
    rr, rrb = _rr()
    R = Recording("bode", path)
    try:
        b = report.track
        sp = np.round(np.asarray(b["speed_rpm"])).astype(np.int64)
        for i, c in enumerate(CHANNELS):
            col = VARIANT_COLOURS[i % len(VARIANT_COLOURS)]
            for key, ent, scale in (("amplitude_pkpk_m", "amplitude_pkpk_um", UM_PER_M), ("phase_lag_deg", "phase_lag_deg", 1.0)):
                R.rec.log(f"/bode/{c}/{ent}", rr.SeriesLines(colors=[col], names=[f"{c} {ent}"]), static=True)
                R.rec.send_columns(f"/bode/{c}/{ent}", indexes=[rr.TimeColumn("speed_rpm", sequence=sp)],
                                   columns=rr.Scalars.columns(scalars=np.asarray(b[c][key]) * scale))
            R.static(f"/bode/{c}/polar", rr.LineStrips2D([np.column_stack([b[c]["re_m"], np.negative(b[c]["im_m"])])
                                                          * UM_PER_M], colors=[col], radii=[0.1]))
        bp = rrb.Blueprint(rrb.Horizontal(
            rrb.Vertical(rrb.TimeSeriesView(name="1X amplitude pk-pk (um)", origin="/bode",
                                            contents=[f"/bode/{c}/amplitude_pkpk_um" for c in CHANNELS]),
                         rrb.TimeSeriesView(name="1X phase lag (deg)", origin="/bode",
                                            contents=[f"/bode/{c}/phase_lag_deg" for c in CHANNELS])),
            rrb.Spatial2DView(name="polar (um)", origin="/bode", contents=[f"/bode/{c}/polar" for c in CHANNELS])),
            collapse_panels=True)
        R.close(bp)
    except BaseException:
        R.abort()
        raise


def view(path) -> int:
    """Open a saved recording in the Rerun viewer (spawns ``rerun``)."""
    import shutil
    import subprocess

    exe = shutil.which("rerun")
    if exe is None:
        raise FileNotFoundError("the Rerun viewer ('rerun') is not installed; pip install rerun-sdk")
    return subprocess.call([exe, str(path)])
