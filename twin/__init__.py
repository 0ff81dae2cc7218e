"""twin: a digital twin of a rigid rotor on active magnetic bearings with an induction motor."""
from twin.machine import Machine, MachineError

__version__ = "0.1.0"
__all__ = ["Machine", "MachineError", "__version__"]
