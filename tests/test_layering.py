"""Lower rooms never import higher ones (the table in docs/architecture.md).

MNE-Python enforces its import layering with a test; this is the same idea on the source text:
every ``import motorlab.X`` / ``from motorlab.X import`` in a room must name an allowed room.
"""

from __future__ import annotations

import ast
import functools
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "motorlab"

#: The shared rooms and what each may import (the table in docs/architecture.md).  No shared
#: room imports ``motorlab.tasks`` or a task.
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
    # the operator console: reads sessions through their observer hook and studies through
    # their files; the session and engine rooms never import it, nor it the CLI
    "console": {"engine", "protocol", "devices", "recording", "analysis", "session"},
}
#: Modules every room may import.
SHARED = {"errors", "limits", "_util", "__version__"}
#: The registry (``motorlab/tasks/*.py``) and every task (``motorlab/tasks/<name>/``) may import
#: every shared room; a task may import the registry, but never another task.
TASK_MAY_IMPORT = set(ALLOWED) | {"tasks"}
#: The top: the pipeline chains the rooms and tasks below the CLI; the CLI may import anything.
TOP = {"pipeline": set(ALLOWED) | {"tasks"}, "cli": set(ALLOWED) | {"tasks", "pipeline"}}
#: Files at the package's top level that are not rooms.
TOP_FILES = {"__init__.py", "errors.py", "limits.py", "_util.py", "pipeline.py"}


@functools.cache
def _tree(path: Path) -> ast.Module:
    """The parsed source of ``path``, once for the three checks that read every module (each
    check only walks the tree).  A test's made-up file has its own ``tmp_path``."""
    return ast.parse(path.read_text(), filename=str(path))


def _imports(path: Path) -> list[tuple[str, int]]:
    """Every motorlab module ``path`` imports, as dotted names below ``motorlab``, with lines.

    ``from motorlab import X`` counts as an import of ``motorlab.X``, and relative imports are
    resolved against the file's package.
    """
    tree = _tree(path)
    package = list(path.relative_to(PACKAGE.parent).with_suffix("").parts[:-1])
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            if module == "motorlab":
                found += [(f"motorlab.{alias.name}", node.lineno) for alias in node.names]
            else:
                found.append((module, node.lineno))
    return [(name, line) for name, line in found if name.startswith("motorlab.")]


def _room_of(path: Path) -> str:
    """``"engine"``, ``"tasks"`` (the registry), ``"task:<name>"``, ``"pipeline"``, ..."""
    parts = path.relative_to(PACKAGE).parts
    if len(parts) == 1:
        return parts[0].removesuffix(".py")
    if parts[0] == "tasks" and len(parts) > 2:
        return f"task:{parts[1]}"
    return parts[0]


def _target(name: str) -> str:
    parts = name.split(".")
    if (
        parts[1] == "tasks"
        and len(parts) > 2
        and not (PACKAGE / "tasks" / f"{parts[2]}.py").exists()
    ):
        return f"task:{parts[2]}"
    return parts[1]


def _violations(path: Path) -> list[str]:
    room = _room_of(path)
    where = path.relative_to(PACKAGE)
    bad = []
    if room in ALLOWED:
        allowed = ALLOWED[room]
    elif room.startswith("task:") or room == "tasks":
        allowed = TASK_MAY_IMPORT
    else:
        allowed = TOP.get(room, set())
    for name, line in _imports(path):
        target = _target(name)
        if target in SHARED or target == room or target == "__init__":
            continue
        if room.startswith("task:") and target.startswith("task:"):
            bad.append(f"{where}:{line} imports {name} (a task never imports another task)")
        elif target.startswith("task:") and room in TOP:
            continue
        elif target not in allowed:
            bad.append(f"{where}:{line} imports {name}")
    return bad


def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def test_every_module_belongs_to_a_room_in_the_table():
    unlisted = []
    for path in _modules():
        parts = path.relative_to(PACKAGE).parts
        if len(parts) == 1:
            if parts[0] not in TOP_FILES:
                unlisted.append(str(path.relative_to(PACKAGE)))
        elif parts[0] not in ALLOWED and parts[0] not in TOP and parts[0] != "tasks":
            unlisted.append(str(path.relative_to(PACKAGE)))
    assert not unlisted, "modules outside every room of the table: " + ", ".join(unlisted)


@pytest.mark.parametrize("room", [*sorted(ALLOWED), "tasks", "pipeline", "cli"])
def test_room_imports_only_allowed_rooms(room):
    bad = []
    for path in _modules():
        here = _room_of(path)
        if here != room and not (room == "tasks" and here.startswith("task:")):
            continue
        bad += _violations(path)
        if room != "cli":
            for name, line in _imports_of_typer(path):
                bad.append(f"{path.relative_to(PACKAGE)}:{line} imports {name} (only the CLI may)")
    assert not bad, "layering broken:\n" + "\n".join(bad)


def _imports_of_typer(path: Path) -> list[tuple[str, int]]:
    tree = _tree(path)
    found = []
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names = [node.module]
        found += [(n, node.lineno) for n in names if n.split(".")[0] == "typer"]
    return found


def test_the_checker_sees_a_task_imported_from_a_shared_room(tmp_path, monkeypatch):
    """The rules catch what they are for (a check that cannot fail checks nothing)."""
    fake = tmp_path / "motorlab"
    for rel, text in {
        "analysis/x.py": "from motorlab.tasks.reaching import measures\n",
        "tasks/reaching/y.py": "from motorlab.tasks.resonance.z import w\n",
        "tasks/resonance/z.py": "from motorlab import analysis\nfrom motorlab.tasks import registry\n",
        "protocol/p.py": "from motorlab import tasks\n",
        "tasks/registry.py": "",
    }.items():
        (fake / rel).parent.mkdir(parents=True, exist_ok=True)
        (fake / rel).write_text(text)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", fake)
    assert _violations(fake / "analysis/x.py")
    assert "another task" in _violations(fake / "tasks/reaching/y.py")[0]
    assert not _violations(fake / "tasks/resonance/z.py")
    assert _violations(fake / "protocol/p.py")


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


def test_a_refused_power_command_imports_no_scipy_pandas_or_statsmodels(tmp_path):
    """``motorlab power`` imports its modules before it checks its arguments: with the
    simulation's analysis (scipy.stats, pandas) and scipy.signal loaded at import, a refusal
    cost two seconds of CPU instead of half a second."""
    code = (
        "import sys\n"
        "from motorlab.cli.main import main\n"
        f"sys.argv = ['motorlab', 'power', {str(PACKAGE.parent / 'protocols/erdogan2014-resonance.yaml')!r},"
        " '--seating', 'S1', '--participants', 'abc']\n"
        "try:\n"
        "    main()\n"
        "except SystemExit as exc:\n"
        "    print('EXIT=' + str(exc.code))\n"
        "heavy = sorted(m for m in ('scipy', 'statsmodels', 'control', 'pandas', 'matplotlib')"
        " if m in sys.modules)\n"
        "print('HEAVY=' + ','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=tmp_path)  # fmt: skip
    assert out.stdout.strip().splitlines()[-2:] == ["EXIT=2", "HEAVY="], out.stdout + out.stderr
    assert "--participants" in out.stderr


def _name_comparisons(path: Path) -> list[str]:
    """Comparisons of something called ``task`` (or ``*.task``) with a literal, e.g.
    ``trial.task == "reaching"`` or ``task in ("resonance", ...)``."""

    def is_task(node: ast.AST) -> bool:
        name = node.attr if isinstance(node, ast.Attribute) else getattr(node, "id", "")
        return name == "task"

    def literal(node: ast.AST) -> bool:
        if isinstance(node, ast.Constant):
            return isinstance(node.value, str)
        return isinstance(node, ast.Tuple | ast.List | ast.Set) and all(map(literal, node.elts))

    found = []
    for node in ast.walk(_tree(path)):
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            if any(map(is_task, sides)) and any(map(literal, sides)):
                found.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    return found


def test_no_task_name_is_compared_outside_the_registry():
    found = []
    for path in _modules():
        rel = str(path.relative_to(PACKAGE))
        if rel == "tasks/registry.py":
            continue
        found += _name_comparisons(path)
    # the plain-text form the issue names, on the same files
    grep = subprocess.run(
        ["grep", "-rn", "--include=*.py", "task ==", str(PACKAGE)], capture_output=True, text=True
    ).stdout.splitlines()
    found += [line for line in grep if not line.startswith(str(PACKAGE / "tasks" / "registry.py"))]
    assert not found, "task names compared outside motorlab/tasks/registry.py:\n" + "\n".join(found)


def test_the_comparison_check_sees_one(tmp_path, monkeypatch):
    fake = tmp_path / "motorlab" / "export" / "x.py"
    fake.parent.mkdir(parents=True)
    fake.write_text('def f(trial):\n    return trial.task == "reaching" or task in ("a", "b")\n')
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", tmp_path / "motorlab")
    assert len(_name_comparisons(fake)) == 2
