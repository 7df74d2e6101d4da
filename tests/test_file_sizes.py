"""No source file over 600 lines (issue 20): a module that long holds more than one idea (STYLE.md 7).

Scans the tracked Python sources of common/, services/ and tools/; the message lists every offender.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 600
EXEMPT: set[str] = set()  # none (high_level.py was split: partition_tree.py, goals.py)


def offenders() -> list[str]:
    found = []
    for folder in ("common", "services", "tools"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = str(path.relative_to(ROOT))
            n = len(path.read_text().splitlines())
            if n > MAX_LINES and rel not in EXEMPT:
                found.append(f"{rel}: {n} lines")
    return found


def test_no_source_file_is_over_600_lines():
    found = offenders()
    assert not found, f"source files over {MAX_LINES} lines:\n" + "\n".join(found)


def test_the_exemption_is_still_needed():
    """When high_level.py is split below the limit, the exemption must go too."""
    for rel in EXEMPT:
        n = len((ROOT / rel).read_text().splitlines())
        assert n > MAX_LINES, f"{rel} has {n} lines now: drop it from EXEMPT"
