"""Regenerate mjcf/spindle.xml, the MJCF of the reference machine (as the engine builds it for a touchdown study, backup rings included)."""
from pathlib import Path

from twin.sim.engine import Simulation
from twin.core.machine import Machine

if __name__ == "__main__":
    out = Path(__file__).resolve().parents[1] / "mjcf" / "spindle.xml"
    out.write_text(Simulation(Machine.reference(), ["touchdown"]).xml)
    print(f"wrote {out}")
