"""Lower rooms never import higher ones (the table in docs/architecture.md).

MNE-Python enforces its import layering with a test; this is the same idea on the source text:
every ``import motorlab.X`` / ``from motorlab.X import`` in a room must name an allowed room.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "motorlab"

ALLOWED = {
    "engine": set(),
    "protocol": {"engine"},
    "recording": set(),
    "devices": {"engine", "protocol"},
    "analysis": {"engine", "protocol", "recording"},
    "session": {"engine", "protocol", "devices", "recording", "analysis"},
    "planning": {"engine", "protocol", "devices", "analysis"},
    "report": {"engine", "protocol", "analysis"},
    "export": {"protocol", "recording"},
}
SHARED = {"errors", "limits", "__init__", "_version", "_util"}


def _imports(path: Path) -> list[tuple[str, int]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.module, node.lineno))
    return found


@pytest.mark.parametrize("room", sorted(ALLOWED))
def test_room_imports_only_allowed_rooms(room):
    bad = []
    for path in sorted((PACKAGE / room).rglob("*.py")):
        for name, line in _imports(path):
            parts = name.split(".")
            if parts[0] == "typer":
                bad.append(f"{path.relative_to(PACKAGE)}:{line} imports typer (only the CLI may)")
            if parts[0] != "motorlab" or len(parts) < 2:
                continue
            target = parts[1]
            if target in SHARED or target == room:
                continue
            if target not in ALLOWED[room]:
                bad.append(f"{path.relative_to(PACKAGE)}:{line} imports motorlab.{target}")
    assert not bad, "layering broken:\n" + "\n".join(bad)


def test_help_imports_no_scipy_or_statsmodels():
    code = (
        "import sys\n"
        "from motorlab.cli.main import app\n"
        "try:\n"
        "    app(['--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = sorted(m for m in ('scipy', 'statsmodels', 'control', 'pandas', 'matplotlib')"
        " if m in sys.modules)\n"
        "print('HEAVY=' + ','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "HEAVY="
