"""The switch between the exact (reference) models and their fast paths.

The fast paths compute the same trace bytes as the exact models with less work: the serial
line hands a matching, unshared line's bytes over at their decision times instead of
sampling a bit-level timeline (`emulators.buses.serial_line`), and the mouse's floor
integrates a frame from per-leg constants instead of re-deriving them every frame
(`emulators.world.floor`). ``SONARHIL_EXACT=1`` in the environment selects the exact
models everywhere (read when a line or a floor is built); tests/test_speed_identity.py runs
both on the golden sessions and the default run and compares the trace bytes.
"""

from __future__ import annotations

import os

EXACT_ENV = "SONARHIL_EXACT"


def exact() -> bool:
    """Whether the exact reference models are asked for (``SONARHIL_EXACT`` set, not 0)."""
    return os.environ.get(EXACT_ENV, "") not in ("", "0")
