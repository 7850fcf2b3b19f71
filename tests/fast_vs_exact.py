"""Run one program on a fresh `VirtualRig` with the fast paths or the exact models
(``SONARHIL_EXACT=1``, read when a rig's lines and floor are built), for tests that compare
what a user sees both ways."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from sonarhil.testing import VirtualRig


def run_program(monkeypatch: pytest.MonkeyPatch, exact: bool, program: Callable[[VirtualRig], Any]) -> tuple[Any, list]:
    """(what ``program`` returned, the rig's trace events)."""
    if exact:
        monkeypatch.setenv("SONARHIL_EXACT", "1")
    else:
        monkeypatch.delenv("SONARHIL_EXACT", raising=False)
    with VirtualRig() as rig:
        seen = program(rig)
        return seen, rig.events
