import atexit
import os
import shutil
import subprocess
import sys
import tempfile

import pytest

from twin.core.machine import Machine

# Rerun's viewer and server read their analytics setting from the user's config folder:
# point it at a private one, with analytics disabled, for everything the tests start.
_CFG = tempfile.mkdtemp(prefix="twin-test-config-")
atexit.register(shutil.rmtree, _CFG, True)
os.environ["XDG_CONFIG_HOME"] = _CFG
os.environ["XDG_DATA_HOME"] = _CFG
# The viewer's update check (a look-up of the latest release) has no switch in Rerun 0.41
# but its saved settings: in the tests every HTTP(S) request goes to a dead loopback port
# instead, so it never leaves the machine; loopback (our own Rerun servers) is exempt.
for _k in ("HTTPS_PROXY", "https_proxy", "HTTP_PROXY", "http_proxy", "ALL_PROXY", "all_proxy"):
    os.environ[_k] = "http://127.0.0.1:9"
for _k in ("NO_PROXY", "no_proxy"):
    os.environ[_k] = "127.0.0.1,localhost,0.0.0.0,::1"


def pytest_configure(config):
    try:
        subprocess.run([sys.executable, "-m", "rerun", "analytics", "disable"], capture_output=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        pass


@pytest.fixture(scope="session")
def machine():
    return Machine.reference()


# The suite runs on every core (pytest-xdist, -n auto --dist loadgroup in pyproject.toml).
# Tests that share a module-scoped fixture (a simulated record, a batch run) go to one
# worker, so it is made once; each value of a parametrised one is its own group. Modules
# whose module fixture is only a lazy cache, each test making its own record, are spread.
SPREAD = {"test_diagnose.py"}


@pytest.hookimpl(tryfirst=True)   # before xdist's own, which turns the groups into node ids
def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.nodeid.split("::")[0]
        if module.rsplit("/", 1)[-1] in SPREAD:
            continue
        params = getattr(getattr(item, "callspec", None), "params", {})
        shared = [name for name, defs in item._fixtureinfo.name2fixturedefs.items() if defs and defs[-1].scope == "module"]
        if shared:
            values = sorted(f"{name}={params[name]}" for name in shared if name in params)
            item.add_marker(pytest.mark.xdist_group(f"{module}[{','.join(values)}]" if values else module))
