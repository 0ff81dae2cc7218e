import os
import subprocess
import sys
import tempfile

import pytest

from twin.machine import Machine

# Rerun's viewer and server read their analytics setting from the user's config folder:
# point it at a private one, with analytics disabled, for everything the tests start.
_CFG = tempfile.mkdtemp(prefix="twin-test-config-")
os.environ["XDG_CONFIG_HOME"] = _CFG
os.environ["XDG_DATA_HOME"] = _CFG


def pytest_configure(config):
    try:
        subprocess.run([sys.executable, "-m", "rerun", "analytics", "disable"], capture_output=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        pass


@pytest.fixture(scope="session")
def machine():
    return Machine.reference()
