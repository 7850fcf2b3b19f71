"""The command line's start-up (sonarhil/cli.py): `main` imports only the chosen command's
module, and what a user sees is what the whole parser (every module imported) shows: the same
top-level help listing every command, the same help for every command and trace verb, the same
parse, the same usage errors."""

from __future__ import annotations

import argparse
import contextlib
import io
import subprocess
import sys

import pytest

from sonarhil import cli

SONARHIL = [sys.executable, "-m", "sonarhil"]
FULL = cli.build_parser()


def sub_parsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


def outcome(parser: argparse.ArgumentParser, argv: list[str]) -> tuple[object, str, str]:
    """(the namespace or the exit code, stdout, stderr) of parsing ``argv``."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            ns = vars(parser.parse_args(argv))  # a parser in it (a command's own): by its prog
            result: object = {k: v.prog if isinstance(v, argparse.ArgumentParser) else v for k, v in ns.items()}
        except SystemExit as exc:
            result = exc.code
    return result, out.getvalue(), err.getvalue()


def test_top_level_help_lists_every_command_without_importing_one():
    code = (
        "import sys\n"
        "from sonarhil import cli\n"
        "try:\n"
        "    cli.main(['--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "mods = [f'sonarhil.{m}' for m in cli.SUBCOMMANDS.values()] + ['numpy', 'emulators', 'mapper', 'conformance']\n"
        "print('IMPORTED', [m for m in mods if m in sys.modules])\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    text, imported = proc.stdout.rsplit("IMPORTED ", 1)
    assert imported.strip() == "[]"
    assert text == FULL.format_help()  # the same text as with every module imported
    for name in cli.SUBCOMMANDS:
        assert f"\n    {name} " in text


@pytest.mark.parametrize("command", list(cli.SUBCOMMANDS))
def test_every_command_help_is_the_whole_parsers(command):
    lazy = sub_parsers(cli.build_parser(command))[command]
    whole = sub_parsers(FULL)[command]
    assert lazy.format_help() == whole.format_help()
    for verb, parser in (
        sub_parsers(whole).items() if any(isinstance(a, argparse._SubParsersAction) for a in whole._actions) else []
    ):
        assert sub_parsers(lazy)[verb].format_help() == parser.format_help()  # trace show, diff, ...


@pytest.mark.parametrize("command", list(cli.SUBCOMMANDS))
def test_every_command_help_from_the_console_script(command):
    proc = subprocess.run([*SONARHIL, command, "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stderr == ""
    assert proc.stdout.startswith(f"usage: sonarhil {command} ")


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["rn"],
        ["--version"],
        ["-x", "check"],
        ["run", "--bogus"],
        ["run", "--stops", "2", "--seed", "3", "--method", "paper"],
        ["check", "t.jsonl", "--json"],
        ["trace", "show", "t.jsonl", "--port", "tic"],
        ["trace", "sh"],
        ["--", "run"],
    ],
)
def test_a_command_line_parses_as_with_the_whole_parser(argv):
    assert outcome(cli.build_parser(cli.command_of(argv)), argv) == outcome(FULL, argv)


def test_main_reads_the_command_from_sys_argv(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["sonarhil", "golden", "--list"])
    assert cli.main() == 0
    assert "srf02-serial" in capsys.readouterr().out
