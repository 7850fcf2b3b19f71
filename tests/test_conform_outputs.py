"""`sonarhil conform --json FILE` / `--junit FILE` where FILE cannot be written: refused before
the program runs, in one line naming the option.

Found in review: `conform --json /no/such/dir/out.jsonl -- ./long-test` ran the whole program (a
firmware test may take minutes), printed PASS, then failed with "error: /no/such/dir/out.jsonl:
No such file or directory", naming neither the option nor that the run's verdict was lost."""

from __future__ import annotations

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
