import os

import pytest

from twin.machine import Machine

os.environ.setdefault("RERUN", "off")


@pytest.fixture(scope="session")
def machine():
    return Machine.reference()


def with_effects(machine, **effects):
    return machine.with_effects(effects)
