"""pytest collection of the selftest checks (``pytest --pyargs sonarhil.selftest``): every check
runs on a fresh emulator rig, which makes each physical set-up itself, so none is skipped here.

No module-level pytest import (the package imports without pytest): the hooks below are plain
functions pytest finds by name, and the one pytest class they need is imported when called."""

from __future__ import annotations

from typing import Any

from sonarhil.selftest.targets import EmulatorTarget


def pytest_collect_file(file_path: Any, parent: Any) -> Any:
    """The check modules are ``check_*.py``: collect them as test modules."""
    if file_path.name.startswith("check_") and file_path.suffix == ".py":
        from pytest import Module

        return Module.from_parent(parent, path=file_path)
    return None


def pytest_generate_tests(metafunc: Any) -> None:
    if "target" in metafunc.fixturenames:
        metafunc.parametrize("target", [EmulatorTarget()], ids=["emulator"])


def pytest_pyfunc_call(pyfuncitem: Any) -> bool | None:
    """Run a check between its target's begin (a fresh rig) and end."""
    target, chk = pyfuncitem.funcargs.get("target"), getattr(pyfuncitem.obj, "selftest_check", None)
    if target is None or chk is None:
        return None
    target.begin(chk)
    try:
        pyfuncitem.obj(target)
    finally:
        target.end()
    return True
