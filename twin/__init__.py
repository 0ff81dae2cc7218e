"""twin: a digital twin of a rigid rotor on active magnetic bearings with an induction motor.

Layers, each importing only those below it (the contract in pyproject.toml):
cli -> batch -> io -> analysis -> sim -> linear -> effects -> core.
"""
from twin import effects  # noqa: F401  (registers the catalogue, which machine files are checked against)
from twin.core.errors import MachineError, TwinError
from twin.core.machine import Machine

__version__ = "0.1.0"
__all__ = ["Machine", "MachineError", "TwinError", "__version__"]
