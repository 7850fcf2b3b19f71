"""Rigs for users' own tests, without pytest: what the pytest plugin's fixtures hand out
(sonarhil/pytest_plugin.py) and what `sonarhil selftest` runs its emulator checks on.

- `VirtualRig`: a rig in virtual time with its trace, the host's ports opened as a program
  opens them (``serial("srf02")``, ``smbus()``, ``spi("adns3080")``), and the world when a
  scenario is used.
- `ServedDevices`: the same devices served in real time behind ptys and the LD_PRELOAD shim,
  for a program in another process (what ``sonarhil exec`` gives its program).
- `judge`: the conformance rules over a trace, the findings at or above a severity, and one
  message that says, per finding, the rule, the datasheet fact, the time and the evidence.

Nothing here imports pytest: the plugin does, and only pytest loads the plugin.
"""

from sonarhil.testing.findings import SEVERITIES, judge, render_finding
from sonarhil.testing.rigs import ServedDevices, VirtualRig, bench_from

__all__ = ["SEVERITIES", "ServedDevices", "VirtualRig", "bench_from", "judge", "render_finding"]
