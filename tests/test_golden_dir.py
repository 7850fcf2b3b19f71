"""`sonarhil golden --dir DIR` where DIR does not exist: a usage error, not four MISSING traces.

Found in review: `sonarhil golden --dir /nonexistent` (a typo, or the path of a checkout not
there) printed MISSING for every golden, advised `sonarhil golden --update NAME` (which would
write into the installed package's traces/, not DIR) and exited 1 as if the traces differed."""

from __future__ import annotations

from sonarhil.cli import main


def test_a_dir_that_does_not_exist_is_one_line_and_exit_2(tmp_path, capsys):
    missing = tmp_path / "no-such-traces"
    assert main(["golden", "--check", "--dir", str(missing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--dir {missing}: no such directory" in err[0]
    assert not missing.exists()
