"""Config reading bounds (emulators/config.py): how long hostile and large inputs take to be
read or refused. Prints one line per case (best of 3, seconds).

    .venv/bin/python bench/bench_config.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from emulators.config import MAX_FILE_BYTES, ConfigError, ScenarioError
from emulators.world.scenario import load_scenario, parse_scenario

# a room and one stop: the smallest scenario that can be right (a scenario needs a closed room)
STOPS = (
    "\n[[walls]]\nclosed = true\npoints = [[-100, -100], [100, -100], [100, 100], [-100, 100]]\n"
    "[[stops]]\nx_cm = 0\ny_cm = 0\n"
)


def timed(label: str, fn) -> None:
    best, outcome = float("inf"), ""
    for _ in range(3):
        t0 = time.perf_counter()
        try:
            fn()
            outcome = "read"
        except ConfigError as exc:
            outcome = f"refused: {str(exc)[:70]}"
        best = min(best, time.perf_counter() - t0)
    print(f"{label:<46} {best:8.4f} s  {outcome}")


def main() -> None:
    text = Path("emulators/world/scenarios/arena.toml").read_text()
    timed("embedded arena (parse + checks)", lambda: parse_scenario(text, "arena.toml"))
    timed("10,000-character line (spaces)", lambda: parse_scenario("seed = 1" + " " * 10_000 + STOPS))
    timed("1,000,000-character line (spaces)", lambda: parse_scenario("seed = 1" + " " * 1_000_000 + STOPS))
    timed(
        "10,000-character line, bad value at its end",
        lambda: parse_scenario(STOPS + "name = [" + "1, " * 3_333 + "]\n"),
    )
    timed("2,000-deep array", lambda: parse_scenario("seed = " + "[" * 2000 + "]" * 2000 + STOPS))
    timed("400-digit integer", lambda: parse_scenario(f"seed = {'9' * 400}" + STOPS))
    timed("5,000-digit integer", lambda: parse_scenario(f"seed = {'9' * 5000}" + STOPS))
    timed("1e308 where an integer is due", lambda: parse_scenario("seed = 1e308" + STOPS))
    near = "# " + "x" * (MAX_FILE_BYTES - 100 - len(STOPS)) + "\n" + STOPS
    timed("1 MiB file (one comment line), read", lambda: parse_scenario(near))
    keys = "".join(f"k{i} = {i}\n" for i in range(MAX_FILE_BYTES // 16))
    timed(f"1 MiB file ({MAX_FILE_BYTES // 16} keys), refused at the model", lambda: parse_scenario(keys + STOPS))
    over = Path("/tmp/sonarhil-bench-config-over.toml")
    over.write_text("# " + "x" * MAX_FILE_BYTES + "\n")
    timed("file over 1 MiB (refused before reading)", lambda: load_scenario(over))
    over.unlink()
    assert issubclass(ScenarioError, ConfigError)


if __name__ == "__main__":
    main()
