"""No module of a shared room runs much over 600 lines (the task interface's rule).

A module that grows past the limit is cut along a real seam (the model vs its fit, the wire
format vs the host loop), keeping the old import path as the public face.  ``LARGE`` lists the
modules still waiting for their cut; a module not on it must stay within the limit.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "motorlab"

#: "About 600 lines": the rule, with room for a docstring paragraph.
MAX_LINES = 650
#: Rooms the rule covers: every shared room (tasks and the CLI have their own shape).
ROOMS = (
    "engine",
    "protocol",
    "recording",
    "devices",
    "analysis",
    "session",
    "planning",
    "report",
    "export",
)
#: Modules allowed over the limit until they are cut (``room/module.py``): none now.
LARGE: frozenset[str] = frozenset()


def _lines(path: Path) -> int:
    return len(path.read_text(encoding="utf-8").splitlines())


def oversized(package: Path, *, limit: int = MAX_LINES, exempt=frozenset()) -> list[str]:
    """``room/module.py (N lines)`` for every shared-room module over ``limit``."""
    found = []
    for room in ROOMS:
        for path in sorted((package / room).rglob("*.py")):
            rel = str(path.relative_to(package))
            if rel not in exempt and (n := _lines(path)) > limit:
                found.append(f"{rel} ({n} lines)")
    return found


def test_no_shared_room_module_over_the_limit():
    big = oversized(PACKAGE, exempt=LARGE)
    assert not big, f"over {MAX_LINES} lines; cut along a seam: " + ", ".join(big)


def test_the_size_check_sees_a_long_module(tmp_path):
    (tmp_path / "analysis").mkdir()
    (tmp_path / "analysis" / "long.py").write_text("x = 1\n" * (MAX_LINES + 1))
    (tmp_path / "analysis" / "short.py").write_text("x = 1\n" * MAX_LINES)
    assert oversized(tmp_path) == [f"analysis/long.py ({MAX_LINES + 1} lines)"]
    assert oversized(tmp_path, exempt={"analysis/long.py"}) == []
