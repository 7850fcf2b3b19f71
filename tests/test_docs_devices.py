"""docs/devices/: the fact tables are the specification the rest of the repository cites.

Every fact ID cited anywhere (code, tests, docs) must exist in a docs/devices/ table, IDs are
unique, every fact row names a source, and nothing refers to files outside the repository.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEVICES = ROOT / "docs" / "devices"
PAGES = ("srf02.md", "tic.md", "cmps03.md", "adns3080.md", "uart.md", "stepper.md")
FACT_ID = re.compile(r"\b(?:SRF02|TIC|CMPS03|ADNS|UART|STEP)-[A-Z][A-Z0-9]*-\d+\b")
CITING_DIRS = ("tests", "emulators", "protocol", "mapper", "conformance", "sonarhil", "docs")
SUFFIXES = {".py", ".md", ".toml", ".c", ".h", ".txt", ".json", ".cfg", ".ini", ".yml", ".yaml"}
# Built from pieces so that this file does not match itself.
OUTSIDE = re.compile(
    "|".join((r"\.\./" + "shared", "shared/" + "datasheets", "shared/" + "design", "data" + "sheets/"))
)


def fact_rows(page: Path) -> list[tuple[str, str, str]]:
    """(ID, statement, source) of every table row whose first cell is a fact ID."""
    rows = []
    for line in page.read_text(encoding="utf-8").splitlines():
        if not line.startswith("|"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and FACT_ID.fullmatch(cells[0]):
            # a statement may contain no "|"; the last cell is the source
            rows.append((cells[0], " | ".join(cells[1:-1]), cells[-1] if len(cells) > 2 else ""))
    return rows


def all_rows() -> list[tuple[str, str, str, str]]:
    return [(page, *row) for page in PAGES for row in fact_rows(DEVICES / page)]


def repo_files() -> list[Path]:
    files = []
    for path in ROOT.rglob("*"):
        rel = path.relative_to(ROOT)
        if rel.parts[0] in {".git", ".venv", "node_modules"} or "egg-info" in rel.parts[0]:
            continue
        if path.is_file() and (path.suffix in SUFFIXES or path.name in {"Makefile", "README"}):
            files.append(path)
    return files


def test_every_page_has_facts_with_ids_of_its_part():
    part = {
        "srf02.md": "SRF02",
        "tic.md": "TIC",
        "cmps03.md": "CMPS03",
        "adns3080.md": "ADNS",
        "uart.md": "UART",
        "stepper.md": "STEP",
    }
    for page in PAGES:
        rows = fact_rows(DEVICES / page)
        assert len(rows) >= 10, f"{page}: only {len(rows)} fact rows found"
        for fid, _, _ in rows:
            assert fid.startswith(part[page] + "-"), f"{page}: {fid} belongs to another part"


def test_fact_ids_are_unique():
    seen: dict[str, str] = {}
    for page, fid, _, _ in all_rows():
        assert fid not in seen, f"{fid} defined twice ({seen[fid]} and {page})"
        seen[fid] = page


def test_every_fact_row_has_a_statement_and_a_source():
    for page, fid, statement, source in all_rows():
        assert statement, f"{page} {fid}: no statement"
        assert source and source != "-", f"{page} {fid}: no source"


def test_decisions_say_so_and_facts_are_not_decisions():
    for page, fid, _, source in all_rows():
        if "-DEC-" in fid:
            assert source.startswith("Decision"), f"{page} {fid}: a decision's source must say 'Decision'"
        else:
            assert not source.startswith("Decision"), f"{page} {fid}: a fact needs a public source"


def test_every_differs_today_mark_is_listed_and_every_listed_one_is_marked():
    for page in PAGES:
        text = (DEVICES / page).read_text(encoding="utf-8")
        marked = set()
        for section in re.split(r"^### ", text, flags=re.M)[1:]:
            if "Emulator status: differs today" in section:
                marked |= set(FACT_ID.findall(section.splitlines()[0]))
        listed = set()
        if "## Differs today" in text:
            tail = text.split("## Differs today", 1)[1]
            listed = {m.group(1) for m in re.finditer(r"^- (\S+):", tail, flags=re.M)}
        assert marked == listed, f"{page}: marked {sorted(marked)} but listed {sorted(listed)}"


def test_every_cited_fact_id_exists():
    defined = {fid for _, fid, _, _ in all_rows()}
    missing = []
    for path in repo_files():
        rel = path.relative_to(ROOT)
        if rel.parts[0] not in CITING_DIRS:
            continue
        for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            for fid in FACT_ID.findall(line):
                if fid not in defined:
                    missing.append(f"{rel}:{n}: {fid}")
    assert not missing, "cited fact IDs not in docs/devices/:\n" + "\n".join(missing)


def test_the_citation_check_sees_a_bad_id():
    # the scanner must be able to fail: an ID of the right shape that no table defines
    defined = {fid for _, fid, _, _ in all_rows()}
    bad = "-".join(("SRF02", "TIMING", "999"))  # built from pieces so the scan above skips it
    assert FACT_ID.findall(f"see {bad}.") == [bad]
    assert bad not in defined


def test_nothing_refers_outside_the_repository():
    hits = []
    for path in repo_files():
        for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if OUTSIDE.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not hits, "references to files outside the repository:\n" + "\n".join(hits)
