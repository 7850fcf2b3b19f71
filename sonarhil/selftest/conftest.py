"""pytest collection of the selftest checks (``pytest --pyargs sonarhil.selftest``): every check
runs on a fresh emulator, which makes each physical set-up itself, so none is skipped here."""

from __future__ import annotations

import pytest

from sonarhil.selftest.targets import EmulatorTarget


def pytest_collect_file(file_path, parent):
    """The check modules are ``check_*.py``: collect them as test modules."""
    if file_path.name.startswith("check_") and file_path.suffix == ".py":
        return pytest.Module.from_parent(parent, path=file_path)
    return None


@pytest.fixture
def target(request):
    t = EmulatorTarget()
    t.begin(request.function.selftest_check)
    try:
        yield t
    finally:
        t.end()
