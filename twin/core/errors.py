"""The twin's errors: every refusal of bad input is a ``TwinError``.

The command line turns a ``TwinError`` into one line on stderr and exit status 2; a run
that had to stop (``SimulationError``, twin.sim.engine) or a machine whose closed loop is
unstable (``UnstableMachine``) exits with status 3.
"""


class TwinError(ValueError):
    """Bad input: the message names the file, row and column, or the key and its range."""


class MachineError(TwinError):
    """A machine file that cannot describe a real machine."""


class MeasurementError(TwinError):
    """A measurement file that cannot be read as a record of the machine."""


class UsageError(TwinError):
    """A command line that asks for something the twin cannot do."""


class RecordTooShort(TwinError):
    """A record that cannot hold the effects to be fitted; says how long it must be."""


class BatchError(TwinError):
    """A batch specification (files or sweep) that cannot be run."""


class UnstableMachine(TwinError):
    """A machine whose closed loop is unstable: the message names the unstable mode (its
    frequency and growth rate). The command line exits with status 3, like a run that had
    to stop: nothing the twin computes of such a machine would describe it."""
