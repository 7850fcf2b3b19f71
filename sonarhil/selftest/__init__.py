"""`sonarhil selftest`: the checks each device's datasheet states, run on the emulators or, through
the real kernel interfaces (a serial port, /dev/i2c-N, /dev/spidevB.C), on real parts.

The checks are the ``test_*`` functions of the ``check_*`` modules here, each registered with
`check` (device, name, the docs/devices fact IDs it checks, a physical set-up if it needs one).
They take one argument, a `Target` (`targets.py`): the ports onto the devices, a clock, and
the way a physical set-up is made (the emulator makes it; on hardware the user confirms it or
the check is "not run"). pytest collects them too: ``pytest --pyargs sonarhil.selftest`` runs
them on the emulators (conftest.py gives the ``target`` fixture); `sonarhil selftest` runs them
with its own small runner (`runner.py`), so the command needs no pytest.
"""

from sonarhil.selftest.core import CHECKS, Check, CheckFailed, NotRun, check, expect

__all__ = ["CHECKS", "Check", "CheckFailed", "NotRun", "check", "expect"]
