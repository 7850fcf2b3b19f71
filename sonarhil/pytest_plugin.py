"""The sonarhil pytest plugin (entry point ``pytest11``: loaded by pytest only, never imported
by the CLI). pytest stays a test-time dependency: this module imports it only inside the hooks
pytest calls, so the module itself imports without it. Inert unless a test uses its fixtures
or its marker: no autouse fixture, no collection, nothing imported from the emulators until a
fixture is set up. docs/plugin.md is the user's page.

Fixtures:

- ``sonarhil_rig``: the bench's devices in virtual time (`sonarhil.testing.VirtualRig`):
  ``.serial("srf02")`` / ``.serial("tic")`` pyserial ports at the device's line settings,
  ``.smbus()``, ``.spi("adns3080")``, ``.clock``, ``.trace`` (also written to a per-test file,
  ``.trace_path``, shown when the test fails), ``.world`` with a scenario.
- ``sonarhil_served``: the same devices in real time behind ptys and the LD_PRELOAD shim
  (`sonarhil.testing.ServedDevices`): ``.placeholders``, ``.env``, ``.run(argv)`` for a C
  driver or a firmware build started with `subprocess`.

Marker ``@pytest.mark.sonarhil(bench=..., scenario=..., fail_on="error", rules=None, seed=None)``:
the rig's settings, and after the test every conformance rule (or those named) over its trace;
findings at or above ``fail_on`` fail the test, each with its rule id, datasheet fact, time and
evidence. A test with the marker gets ``sonarhil_rig`` even if it does not ask for it (its code
can open ``sonarhil://srf02`` itself). Without the marker no rule runs.

Options: ``--sonarhil-bench FILE`` and ``--sonarhil-scenario NAME|PATH`` for tests whose marker
does not say; ``--sonarhil-trace-dir DIR`` (default: pytest's temporary directory) and
``--sonarhil-keep-traces`` (keep the traces of passing tests too; by default only failing
tests' traces are kept).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pytest

MARKER = "sonarhil"
MARKER_KEYS = ("bench", "scenario", "fail_on", "rules", "seed")
FIXTURES = ("sonarhil_rig", "sonarhil_served")
MARKER_HELP = (
    "sonarhil(bench=None, scenario=None, fail_on='error', rules=None, seed=None): the rig's bench and "
    "scenario, and after the test the conformance rules over its trace; findings at or above fail_on "
    "('info', 'warning', 'error'; 'never' reports only) fail the test"
)


@dataclass
class _Used:
    """A rig a test used: what makereport judges and the finalizer cleans up."""

    devices: Any
    trace_path: Path
    failed: bool = False


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("sonarhil", "sonarhil emulated devices (sonarhil_rig, sonarhil_served)")
    group.addoption(
        "--sonarhil-bench", metavar="FILE", default=None, help="bench file for tests whose marker names none"
    )
    group.addoption(
        "--sonarhil-scenario", metavar="NAME|PATH", default=None, help="scenario for tests whose marker names none"
    )
    group.addoption(
        "--sonarhil-trace-dir", metavar="DIR", default=None, help="where the per-test traces go (default: pytest's tmp)"
    )
    group.addoption(
        "--sonarhil-keep-traces", action="store_true", default=False, help="keep the traces of passing tests too"
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", MARKER_HELP)
    config.pluginmanager.register(_make_plugin(), "sonarhil-fixtures")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test with the marker and neither fixture gets ``sonarhil_rig``: the rules need a trace."""
    for item in items:
        names = getattr(item, "fixturenames", None)
        if item.get_closest_marker(MARKER) is not None and names is not None and not set(FIXTURES) & set(names):
            names.append("sonarhil_rig")


def _settings(node: pytest.Item) -> dict[str, Any]:
    """The marker's keywords; a ValueError naming what is wrong."""
    marker = node.get_closest_marker(MARKER)
    if marker is None:
        return {}
    if marker.args:
        raise ValueError(f"@pytest.mark.sonarhil takes keywords only ({', '.join(MARKER_KEYS)})")
    unknown = sorted(set(marker.kwargs) - set(MARKER_KEYS))
    if unknown:
        known, bad = ", ".join(MARKER_KEYS), ", ".join(unknown)
        raise ValueError(f"@pytest.mark.sonarhil: unknown keyword(s) {bad}; known: {known}")
    return dict(marker.kwargs)


def _rule_names(settings: dict[str, Any]) -> list[str] | None:
    rules = settings.get("rules")
    return [rules] if isinstance(rules, str) else rules


def _check_marker(settings: dict[str, Any]) -> None:
    """``fail_on``, ``rules`` and ``seed`` as the rules and bench files take them (their own
    messages); a ValueError naming what is wrong."""
    from emulators.bench import check_bench
    from sonarhil.testing import judge

    rules = settings.get("rules")
    if rules is not None and not (
        isinstance(rules, str) or (isinstance(rules, (list, tuple)) and all(isinstance(r, str) for r in rules))
    ):
        raise ValueError(f"rules must be a rule name or a list of them, got {rules!r}")
    judge([], fail_on=settings.get("fail_on", "error"), rules=_rule_names(settings))
    if settings.get("seed") is not None:
        check_bench({"seed": settings["seed"]}, "@pytest.mark.sonarhil")


def _checked_settings(request: pytest.FixtureRequest) -> dict[str, Any]:
    """The marker's settings, checked at set-up: a mistake is the test's one-line error before
    its body runs, never a "finding" noticed afterwards (where a test failing for its own
    reason would hide it)."""
    import pytest

    try:
        settings = _settings(request.node)
        _check_marker(settings)
    except ValueError as exc:  # (a BenchError too) failed outside the handler: no chained traceback
        text = str(exc)
    else:
        return settings
    pytest.fail(text if text.startswith("@pytest.mark") else f"@pytest.mark.sonarhil: {text}", pytrace=False)


def _built(make: Callable[[], Any]) -> Any:
    """``make()``; a bench or scenario that cannot be used is the config reader's one line, no
    traceback (failed outside the handler, so no chained one either)."""
    import pytest

    from emulators.config import ConfigError

    try:
        return make()
    except ConfigError as exc:
        text = f"sonarhil: {exc}"
    pytest.fail(text, pytrace=False)


def _trace_path(request: pytest.FixtureRequest, kind: str) -> Path:
    chosen = request.config.getoption("sonarhil_trace_dir")
    if chosen:
        root = Path(chosen)
    else:
        root = request.getfixturevalue("tmp_path_factory").getbasetemp() / "sonarhil-traces"
    root.mkdir(parents=True, exist_ok=True)
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", request.node.nodeid).strip("_")[-150:]
    return root / f"{name}.{kind}.jsonl"


def _judge(item: pytest.Item, used: list[_Used]) -> tuple[list[str], list[str]]:
    """(lines of every finding, lines of the failing ones) over the traces the test made."""
    from sonarhil.testing import judge, render_finding

    settings = _settings(item)
    fail_on = settings.get("fail_on", "error")
    rules = _rule_names(settings)
    every: list[str] = []
    failing: list[str] = []
    for u in used:
        u.devices.complete_trace()
        found, bad = judge(u.devices.events, fail_on=fail_on, rules=rules)
        every += [render_finding(d) for d in found]
        failing += [render_finding(d) for d in bad]
    return every, failing


def _make_plugin() -> object:
    """The fixtures and the report hook, built here because they need pytest's decorators."""
    import pytest

    used_key = pytest.StashKey[list[_Used]]()

    def register(request: pytest.FixtureRequest, devices: Any, path: Path) -> _Used:
        used = _Used(devices, path)
        request.node.stash.setdefault(used_key, []).append(used)
        return used

    def finish(request: pytest.FixtureRequest, used: _Used) -> None:
        used.devices.close()
        if not used.failed and not request.config.getoption("sonarhil_keep_traces"):
            used.trace_path.unlink(missing_ok=True)

    class SonarhilFixtures:
        @pytest.fixture
        def sonarhil_rig(self, request: pytest.FixtureRequest) -> Iterator[Any]:
            """The bench's devices in virtual time for this test (`sonarhil.testing.VirtualRig`)."""
            from sonarhil.testing import VirtualRig

            settings = _checked_settings(request)
            bench = settings.get("bench", request.config.getoption("sonarhil_bench"))
            scenario = settings.get("scenario", request.config.getoption("sonarhil_scenario"))
            path = _trace_path(request, "rig")
            rig = _built(
                lambda: VirtualRig(
                    bench,
                    scenario=scenario,
                    seed=settings.get("seed"),
                    trace_path=path,
                    header={"command": "pytest", "test": request.node.nodeid},
                )
            )
            used = register(request, rig, path)
            try:
                yield rig
            finally:
                finish(request, used)

        @pytest.fixture
        def sonarhil_served(self, request: pytest.FixtureRequest) -> Iterator[Any]:
            """The bench's devices in real time behind ptys and the shim (`sonarhil.testing.ServedDevices`)."""
            from sonarhil.testing import ServedDevices

            settings = _checked_settings(request)
            if settings.get("scenario") is not None:
                pytest.fail("sonarhil_served serves a bench; a scenario needs sonarhil_rig", pytrace=False)
            bench = settings.get("bench", request.config.getoption("sonarhil_bench"))
            path = _trace_path(request, "served")
            header = {"command": "pytest", "test": request.node.nodeid}
            served = _built(lambda: ServedDevices(bench, seed=settings.get("seed"), trace_path=path, header=header))
            used = register(request, served, path)
            try:
                yield served
            finally:
                finish(request, used)

        @pytest.hookimpl(wrapper=True)
        def pytest_runtest_makereport(
            self, item: pytest.Item, call: pytest.CallInfo[None]
        ) -> Generator[None, pytest.TestReport, pytest.TestReport]:
            report = yield
            used = item.stash.get(used_key, None)
            if not used:
                return report
            if report.when == "call" and item.get_closest_marker(MARKER) is not None:
                try:
                    every, failing = _judge(item, used)
                except ValueError as exc:  # refused at set-up already (_checked_settings); a rule's own error
                    every, failing = [], [f"@pytest.mark.sonarhil: {exc}"]
                if failing and report.passed:
                    report.outcome = "failed"
                    head = f"sonarhil: {len(failing)} conformance finding(s) over the test's trace:"
                    report.longrepr = "\n".join([head, *("  " + line for line in failing)])
                elif every:
                    report.sections.append(("sonarhil findings", "\n".join(every)))
            if report.failed:
                for u in used:
                    u.failed = True
                report.sections.append(("sonarhil trace", "\n".join(str(u.trace_path) for u in used)))
            return report

    return SonarhilFixtures()
