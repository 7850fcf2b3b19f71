"""`sonarhil conform --json FILE` / `--junit FILE` where FILE cannot be written: refused before
the program runs, in one line naming the option.

Found in review: `conform --json /no/such/dir/out.jsonl -- ./long-test` ran the whole program (a
firmware test may take minutes), printed PASS, then failed with "error: /no/such/dir/out.jsonl:
No such file or directory", naming neither the option nor that the run's verdict was lost."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

SONARHIL = [sys.executable, "-m", "sonarhil"]


@pytest.mark.parametrize("option", ["--json", "--junit"])
@pytest.mark.parametrize("where", ["missing-dir/out.txt", "a-dir"])
def test_an_unwritable_report_path_is_refused_before_the_program_runs(tmp_path, option, where):
    (tmp_path / "a-dir").mkdir()
    ran = tmp_path / "ran"
    target = tmp_path / where
    proc = subprocess.run(
        [*SONARHIL, "conform", "--target-cm", "100", option, str(target), "--", "touch", str(ran)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert not ran.exists()  # refused before the program ran
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{option} {target}" in lines[0], proc.stderr


class _ClosedPipe:
    """sys.stdout of `sonarhil conform ... | head -1` once head has gone."""

    def write(self, _text):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(32, "Broken pipe")


def test_the_programs_output_is_still_read_and_judged_when_our_stdout_is_gone():
    """Found in review: with `| head -2` the echo's BrokenPipeError killed the reader thread, the
    program blocked on its full pty until --timeout (600 s by default), and its readings were lost."""
    from sonarhil.conform import LineReader

    reader = LineReader(lambda: 0, echo=_ClosedPipe())
    reader.start()
    line = b'{"device": "srf02", "value": 100, "unit": "cm"}\n'
    os.write(reader.slave, line * 3)
    reader.close_slave()
    reader.finish()
    assert len(reader.readings) == 3 and reader.lines == 3
