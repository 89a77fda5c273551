import os
import sys

import warp as wp

sys.path.insert(0, os.path.dirname(__file__))
wp.config.quiet = True
# the machine's run-time ledger (warpdem.run.costs) stays out of the tests' estimates: a test
# that needs it points WARPDEM_COSTS at a file of its own
os.environ["WARPDEM_COSTS"] = "off"

from warpdem.calib.spec_check import trust_procedures  # noqa: E402

# the analytic stand-in simulator of tests/test_calib.py is named by the tests' specifications
trust_procedures("test_calib")


import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _effects_registry_per_module():
    """Each test module starts with the effects registry as it found it: an effect file a module
    registers (a study's user effect) must not become a candidate of another module's diagnosis."""
    from warpdem import effects

    with effects.scope():
        yield
