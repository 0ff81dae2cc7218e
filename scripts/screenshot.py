"""Make docs/viewer.png: the demo measurement compared with the plain model, as the
Rerun viewer shows it (headless; needs Vulkan, e.g. Debian's mesa-vulkan-drivers).

    python scripts/screenshot.py [--rrd twin-demo/demo.rrd]
"""
import argparse
import tempfile
from pathlib import Path

from twin.analysis import measurement
from twin.io import recording
from twin.sim.sensors import add_sensor_errors
from twin.analysis.diagnosis import diagnose
from twin.sim.engine import Options, simulate
from twin.core.machine import Machine

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "viewer.png"))
    a = ap.parse_args()
    ref = Machine.reference()
    with tempfile.TemporaryDirectory() as d:
        res = simulate(ref.with_effects({"ump": {"scale": 1.3, "field_angle": 1.0}}), ["ump"], rpm=2304,
                       duration=8.0, settle=2.0, options=Options(progress=False))
        p = Path(d) / "m.csv.gz"
        measurement.write(add_sensor_errors(res, 0.3, 5.0, 1), p)
        meas = measurement.read(p, ref)
        diagnosis = diagnose(meas, ref, [])
        rrd = Path(d) / "diag.rrd"
        recording.save_diagnosis(meas, diagnosis, rrd)
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        recording.screenshot(rrd, a.out)
    print(f"wrote {a.out}")
