"""The command line as a user meets it: --version, the help texts, option bounds, exit codes
and one-line errors (issue 15)."""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import io
import math
import os
import re
import shlex
import subprocess
import sys
import textwrap

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from emulators.bench import check_bench, load_bench
from emulators.config import ConfigError
from emulators.world.scenario import parse_scenario
from sonarhil import check as check_cmd
from sonarhil import cli, options, serve

SONARHIL = [sys.executable, "-m", "sonarhil"]
COMMANDS = list(cli.SUBCOMMANDS)
ONE_STOP = (  # one stop in a room: the smallest scenario that can be right
    "[[walls]]\nclosed = true\npoints = [[-100, -100], [100, -100], [100, 100], [-100, 100]]\n"
    "[[stops]]\nx_cm = 0\ny_cm = 0\n"
)
PARSER = cli.build_parser()


def sonarhil(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([*SONARHIL, *args], capture_output=True, text=True, timeout=60, **kw)


def help_text(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit) as exc:
        cli.main([*argv, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


def parses(argv: list[str]) -> bool:
    """Whether the command line parser accepts ``argv`` (a usage error is SystemExit 2)."""
    with contextlib.redirect_stderr(io.StringIO()):
        try:
            PARSER.parse_args(argv)
        except SystemExit as exc:
            assert exc.code == 2
            return False
    return True


# ---------------------------------------------------------------- --version


def test_version_is_the_installed_distributions(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"sonarhil {importlib.metadata.version('sonarhil')}"


def test_version_from_the_console_script():
    out = sonarhil("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"sonarhil {importlib.metadata.version('sonarhil')}"


def test_no_package_imports_pytest_or_hypothesis_at_run_time():
    """They are in the test extra only: every module of ours imports without them."""
    script = textwrap.dedent(
        """
        import importlib, pkgutil, sys
        sys.modules["pytest"] = sys.modules["hypothesis"] = None  # importing either now fails
        for top in ("protocol", "emulators", "mapper", "conformance", "sonarhil"):
            pkg = importlib.import_module(top)
            for info in pkgutil.walk_packages(pkg.__path__, top + "."):
                if info.name != "sonarhil.__main__":
                    importlib.import_module(info.name)
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    requires = importlib.metadata.requires("sonarhil") or []
    runtime = [r for r in requires if "extra ==" not in r]
    assert not [r for r in runtime if re.match(r"(pytest|hypothesis)\b", r)], runtime


# ---------------------------------------------------------------- help


def test_top_level_help_lists_run_first_and_reads_like_a_manual(capsys):
    text = help_text(capsys)
    listed = [m.group(1) for m in re.finditer(r"^    (\w+) ", text, re.M)]
    assert listed == list(cli.SUBCOMMANDS) and listed[:4] == ["run", "serve", "exec", "check"]
    assert "examples:" in text and "--version" in text and "SONARHIL_DEBUG=1" in text
    assert "``" not in text and "a module" not in text and "add_parser" not in text


def test_top_level_help_says_which_commands_exit_1_and_aligns_its_examples(capsys):
    """Found in review: the exit-status line named only check and golden for status 1 (conform
    and selftest exit 1 too) and one example's description stood off its column."""
    text = help_text(capsys)
    flat = " ".join(text.split())
    assert "(check, conform, golden, selftest)" in flat and "130 an interrupted run" in flat
    block = text.split("examples:", 1)[1].split("\n\n", 1)[0]
    columns = {len(m.group(1)) for m in re.finditer(r"^(  sonarhil .*?\s{2,})\S", block, re.M)}
    assert len(columns) == 1, block


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_help_has_examples_and_no_markup(capsys, command):
    text = help_text(capsys, command)
    assert "examples:" in text
    assert f"  sonarhil {command}" in text.split("examples:", 1)[1]
    assert "``" not in text and "emulators/" not in text and "mapper/" not in text
    assert not re.search(r"`[^`]+`", text), "no RST/markdown code spans"


def test_run_help_shows_its_defaults(capsys):
    text = " ".join(help_text(capsys, "run").split())
    for default in (
        "(default: arena)",
        "(default: out/SCENARIO-METHOD",
        "(default: the scenario's seed, 0 if its file sets none)",
        "(default: grid)",
        "in cm, 1..100 (default: 5)",
        "1..1000 (default: all)",
        "paper-fig3",
    ):
        assert default in text, default


@pytest.mark.parametrize("command", ["serve", "exec"])
def test_serve_and_exec_help_show_defaults_and_describe_the_bench_file(capsys, command):
    text = help_text(capsys, command)
    flat = " ".join(text.split())
    assert "(default: the bench file's seed, else 0)" in flat
    assert "(default: the bench file's target_cm, else 100)" in flat
    assert "(default: no trace)" in flat
    for key in ("seed =", "target_cm =", "timeout_ms =", "[srf02]", "mode =", "addresses =", "i2c_busy =", "busy =",
                "busy_ms =", "version =",  # found in review: selftest --write-bench writes them
                "[devices]", "[i2c]", "path =", "bus_hz =", "[spi]", "[faults.<target>]"):  # fmt: skip
        assert key in text, key


def test_exec_help_says_the_shells_exit_statuses(capsys):
    flat = " ".join(help_text(capsys, "exec").split())
    assert "127 if the program is not found, 126 if it cannot be executed" in flat
    assert "-- CMD [ARGS...]" in flat


def _examples(text: str) -> list[list[str]]:
    """The ``sonarhil ...`` lines of a help's example block, as argv (comments cut off)."""
    out = []
    for line in text.split("examples:", 1)[1].splitlines():
        line = line.strip()
        if line.startswith("sonarhil ") and "COMMAND" not in line:
            out.append(shlex.split(re.split(r"\s{2,}", line)[0])[1:])
    return out


@pytest.mark.parametrize("command", [None, *COMMANDS])
def test_the_examples_in_the_help_parse(capsys, command):
    text = help_text(capsys, *([command] if command else []))
    examples = _examples(text)
    assert examples
    for argv in examples:
        assert parses(argv), argv


def test_the_bench_file_in_serves_help_is_a_valid_bench(tmp_path):
    block = serve.EPILOG.split("a bench.toml", 1)[1].split("\n", 1)[1]
    path = tmp_path / "bench.toml"
    path.write_text(textwrap.dedent(block))
    bench = load_bench(path)
    assert bench.file.srf02.mode == "i2c" and bench.addresses == (0xE0,) and "tic" in bench.faults


# ---------------------------------------------------------------- bounds


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["run", "--seed", "-3"], "--seed"),
        (["serve", "--seed", "-3"], "--seed"),
        (["exec", "--seed", str(2**63), "--", "true"], "--seed"),
        (["run", "--cell-cm", "0"], "--cell-cm"),
        (["run", "--cell-cm", "inf"], "--cell-cm"),
        (["run", "--stops", "0"], "--stops"),
        (["run", "--stops", "1001"], "--stops"),
        (["serve", "--target-cm", "-1"], "--target-cm"),
        (["exec", "--target-cm", "nan", "--", "true"], "--target-cm"),
    ],
)
def test_an_out_of_range_option_is_a_usage_error_naming_it(capsys, argv, option):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"usage: sonarhil {argv[0]} ")
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"sonarhil {argv[0]}: error: argument {option}: must be ")
    assert f"got {argv[argv.index(option) + 1]!r}" in last


def test_seed_minus_3_from_the_console_script():
    out = sonarhil("run", "--seed", "-3")
    assert out.returncode == 2 and out.stdout == ""
    assert "usage: sonarhil run" in out.stderr and "argument --seed" in out.stderr
    assert "Traceback" not in out.stderr


def _file_accepts_seed(value: int) -> bool:
    accepted = []
    for read in (
        lambda: parse_scenario(f"seed = {value}\n{ONE_STOP}", "<t>", "t"),
        lambda: check_bench({"seed": value}),
    ):
        try:
            read()
            accepted.append(True)
        except ConfigError:
            accepted.append(False)
    assert accepted[0] == accepted[1], (value, accepted)  # scenario and bench files agree
    return accepted[0]


@given(st.integers(min_value=-(2**65), max_value=2**65))
@example(-1)
@example(0)
@example(1)
@example(2**63 - 2)
@example(2**63 - 1)
@example(2**63)
def test_a_seed_the_cli_accepts_is_one_a_file_accepts(value):
    cli_ok = [
        parses([cmd, "--seed", str(value), *rest])
        for cmd, rest in (("run", []), ("serve", []), ("exec", ["--", "true"]))
    ]
    assert cli_ok == [cli_ok[0]] * 3
    assert cli_ok[0] == _file_accepts_seed(value)


def test_the_seed_bounds_are_the_files():
    assert (options.SEED_MIN, options.SEED_MAX) == (0, 2**63 - 1)
    assert _file_accepts_seed(options.SEED_MAX) and not _file_accepts_seed(options.SEED_MAX + 1)
    assert _file_accepts_seed(options.SEED_MIN) and not _file_accepts_seed(options.SEED_MIN - 1)


@given(st.floats(allow_nan=True, allow_infinity=True) | st.floats(min_value=-1.0, max_value=1e6 + 1))
@example(0.0)
@example(-0.0)
@example(-1e-300)
@example(1e6)
@example(math.nextafter(1e6, math.inf))
def test_a_target_the_cli_accepts_is_one_a_bench_file_accepts(value):
    try:
        check_bench({"target_cm": value})
        file_ok = True
    except ConfigError:
        file_ok = False
    assert parses(["serve", "--target-cm", repr(value)]) == file_ok


def test_options_at_their_bounds_are_accepted():
    for argv in (
        ["run", "--cell-cm", "1", "--stops", "1000", "--seed", "0"],
        ["run", "--cell-cm", "100", "--stops", "1", "--seed", str(2**63 - 1)],
        ["serve", "--target-cm", "0", "--seed", "0"],
        ["exec", "--target-cm", "1000000", "--", "true"],
    ):
        assert parses(argv), argv


# ---------------------------------------------------------------- exec's exit codes


def test_exec_a_command_not_found_exits_127():
    out = sonarhil("exec", "--", "sonarhil-no-such-command")
    assert out.returncode == 127, out.stderr
    assert out.stderr.strip() == "sonarhil exec: sonarhil-no-such-command: command not found"


def test_exec_a_missing_path_exits_127(tmp_path):
    missing = tmp_path / "nope"
    out = sonarhil("exec", "--", str(missing))
    assert out.returncode == 127 and out.stderr.strip() == f"sonarhil exec: {missing}: No such file or directory"


@pytest.mark.parametrize("kind", ["no x bit", "a directory", "no #! line"])
def test_exec_something_that_cannot_be_executed_exits_126(tmp_path, kind):
    path = tmp_path / "thing"
    if kind == "a directory":
        path.mkdir()
    else:
        path.write_bytes(b"#!/bin/sh\nexit 0\n" if kind == "no x bit" else b"\x7fELF-not-really\n")
        path.chmod(0o644 if kind == "no x bit" else 0o755)
    out = sonarhil("exec", "--", str(path))
    assert out.returncode == 126, (out.returncode, out.stderr)
    assert out.stderr.startswith(f"sonarhil exec: {path}: ") and len(out.stderr.splitlines()) == 1


def test_exec_a_usage_error_still_exits_2():
    out = sonarhil("exec")
    assert out.returncode == 2 and "no command given" in out.stderr


# ---------------------------------------------------------------- check's trace errors


def test_check_a_missing_trace_says_so_in_one_line():
    out = sonarhil("check", "/nonexistent")
    assert out.returncode == 2
    assert out.stderr == "sonarhil check: error: /nonexistent: no such trace file\n"


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (b'{"format": "sonarhil-tra', "the header line is cut short"),
        (b"", "empty trace"),
        (b"not json\n", "line 1: not valid JSON"),
        (b'{"format": "x"}\xff\n', "not a sonarhil trace (byte 0xff at offset 15 is not ASCII)"),
    ],
)
def test_a_bad_trace_is_one_line_naming_the_file_once(capsys, tmp_path, content, why):
    path = tmp_path / "t.jsonl"
    path.write_bytes(content)
    assert cli.main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and why in err
    assert err.count(str(path)) == 1


def test_check_without_a_trace_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["check"])
    assert exc.value.code == 2 and "a trace file is needed" in capsys.readouterr().err


def test_a_bad_bench_file_names_the_file_and_field_once(capsys, tmp_path):
    bench = tmp_path / "bench.toml"
    bench.write_text('[srf02]\nmode = "spi"\n')
    assert cli.main(["serve", "--bench", str(bench)]) == 2
    err = capsys.readouterr().err
    assert err.count(str(bench)) == 1 and err.count("srf02.mode") == 1 and len(err.splitlines()) == 1


@pytest.mark.parametrize("command", ["serve", "exec"])
def test_a_misspelled_fault_target_names_the_file_line_and_target_once(capsys, tmp_path, command):
    bench = tmp_path / "bench.toml"
    bench.write_text("seed = 1\n[faults.srf2]\ndrop = 0.1\n")
    argv = [command, "--bench", str(bench)] + (["--", "true"] if command == "exec" else [])
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert f"{bench}:2: faults.srf2: " in err and err.count(str(bench)) == 1 and err.count("srf2:") == 1
    assert len(err.splitlines()) == 1


def test_a_bad_scenario_names_the_file_line_and_field_once(capsys, tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(ONE_STOP.replace("x_cm = 0", 'x_cm = "a"'))
    assert cli.main(["run", str(scenario), "--no-progress", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{scenario}:5: stops[0].x_cm: must be a number" in err
    assert err.count(str(scenario)) == 1 and err.count("x_cm") == 1 and len(err.splitlines()) == 1


# ---------------------------------------------------------------- unexpected errors


def _boom(args: argparse.Namespace) -> int:
    raise RuntimeError("the model exploded\nwith a second line")


def test_an_unexpected_exception_is_one_line_and_exit_2(capsys, monkeypatch):
    monkeypatch.delenv("SONARHIL_DEBUG", raising=False)
    monkeypatch.setattr(check_cmd, "run", _boom)
    assert cli.main(["check", "--list"]) == 2
    captured = capsys.readouterr()
    assert captured.err == (
        "sonarhil check: error: RuntimeError: the model exploded with a second line "
        "(unexpected; set SONARHIL_DEBUG=1 for the traceback)\n"
    )
    assert "Traceback" not in captured.err


def test_sonarhil_debug_shows_the_traceback(capsys, monkeypatch):
    monkeypatch.setenv("SONARHIL_DEBUG", "1")
    monkeypatch.setattr(check_cmd, "run", _boom)
    assert cli.main(["check", "--list"]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "_boom" in err
    assert err.strip().splitlines()[-1] == "sonarhil check: error: RuntimeError: the model exploded with a second line"


def test_an_oserror_reads_as_file_and_reason(capsys, monkeypatch):
    def fail(args):
        raise FileNotFoundError(2, "No such file or directory", "/some/where")

    monkeypatch.setattr(check_cmd, "run", fail)
    assert cli.main(["check", "--list"]) == 2
    assert capsys.readouterr().err == "sonarhil check: error: /some/where: No such file or directory\n"


def test_an_unexpected_exception_from_the_console_script_has_no_traceback(tmp_path):
    # a sitecustomize that breaks `check` in the child process
    (tmp_path / "sitecustomize.py").write_text(
        "import sonarhil.check\ndef run(args):\n    raise KeyError('rules')\nsonarhil.check.run = run\n"
    )
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    env.pop("SONARHIL_DEBUG", None)
    out = sonarhil("check", "--list", env=env)
    assert out.returncode == 2
    assert (
        out.stderr == "sonarhil check: error: KeyError: 'rules' (unexpected; set SONARHIL_DEBUG=1 for the traceback)\n"
    )


def test_a_reader_that_closes_the_pipe_ends_the_command_quietly_with_141(tmp_path):
    """``sonarhil trace show T | head -1``: the writer stops as shell tools do (128 + SIGPIPE),
    without a Broken pipe error line. The listing of paper-fig3's tour (about 0.9 MB; one stop's
    is 63 kB) is far beyond a pipe's 64 KiB buffer, so the writer meets the closed pipe."""
    out = tmp_path / "run"
    assert cli.main(["run", "paper-fig3", "--no-calibrate", "--no-progress", "--out", str(out)]) == 0
    proc = subprocess.Popen(
        [sys.executable, "-m", "sonarhil", "trace", "show", str(out / "trace.jsonl")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.readline()
    proc.stdout.close()
    assert proc.wait(timeout=60) == 141
    assert proc.stderr.read() == b""
