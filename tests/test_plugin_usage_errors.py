"""The pytest plugin's usage errors (docs/plugin.md, "The marker": "An unknown keyword, an
unknown rule or `fail_on` value is a one-line usage error naming it"), as a user meets them.

Found in review: a bad ``fail_on`` or rule name was only noticed after the test's call, as if
it were a finding, so a test that failed for its own reason lost it (the user believed the
rules had run); and a missing bench file, an unknown scenario or a marker typo showed pages
of the plugin's and the config reader's source instead of one line."""

from __future__ import annotations

import pytest

# imported before pytester's in-process runs snapshot sys.modules (numpy cannot be imported
# twice in one process; see tests/test_plugin_rig.py)
import emulators.world.world  # noqa: F401
import sonarhil.testing  # noqa: F401

pytest_plugins = ["pytester"]


def run(pytester: pytest.Pytester, body: str, *args: str) -> tuple[pytest.RunResult, str]:
    pytester.makepyfile(test_user="import pytest\n" + body)
    result = pytester.runpytest("-p", "no:cacheprovider", *args)
    return result, result.stdout.str() + result.stderr.str()


def test_a_bad_fail_on_or_rule_is_reported_even_when_the_test_fails_on_its_own(pytester):
    result, out = run(
        pytester,
        """
@pytest.mark.sonarhil(fail_on="sometimes")
def test_bad_fail_on(sonarhil_rig):
    assert 1 == 2

@pytest.mark.sonarhil(rules="srf02-serial-wiat")
def test_typo_rule(sonarhil_rig):
    assert 1 == 2
""",
    )
    result.assert_outcomes(errors=2)  # refused at set-up: the test body never ran
    assert "'sometimes'" in out and "unknown rule(s) srf02-serial-wiat" in out
    assert "assert 1 == 2" not in out


@pytest.mark.parametrize(
    ("marker", "says"),
    [
        ('bench="no-such-bench.toml"', "no-such-bench.toml: no such file"),
        ('scenario="no-such-scene"', "no-such-scene: no such file or embedded scenario"),
        ('bench={"srf02": {"mode": "spi"}}', 'srf02.mode: must be one of "i2c", "serial", got "spi"'),
        ('benchh="x.toml"', "unknown keyword(s) benchh"),
        ('fail_on="sometimes"', "fail_on must be one of"),
        ("seed=-1", "seed: must be an integer between 0 and 9223372036854775807, got -1"),  # ran with -1
        ('seed="abc"', 'seed: must be an integer between 0 and 9223372036854775807, got "abc"'),  # TypeError
        ("rules=123", "rules must be a rule name or a list of them, got 123"),  # TypeError
    ],
)
def test_a_bad_marker_is_one_line_without_a_traceback(pytester, marker, says):
    result, out = run(pytester, f"\n@pytest.mark.sonarhil({marker})\ndef test_it(sonarhil_rig):\n    pass\n")
    result.assert_outcomes(errors=1)
    lines = [line for line in out.splitlines() if says in line]
    assert lines, out
    assert "Traceback" not in out and "def " not in out.replace("def test_it", ""), out  # no source shown
    assert "During handling" not in out, out  # nor a chained exception


def test_a_missing_bench_on_the_command_line_is_one_line(pytester):
    result, out = run(pytester, "\ndef test_it(sonarhil_rig):\n    pass\n", "--sonarhil-bench", "nope.toml")
    result.assert_outcomes(errors=1)
    assert "nope.toml: no such file" in out and "def " not in out.replace("def test_it", ""), out
