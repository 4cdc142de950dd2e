"""The import rules: trainer/sim stands alone; trainer never imports backend."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def imported_modules(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            prefix = "." * node.level
            out.add(prefix + (node.module or ""))
    return out


def test_simulator_imports_nothing_else_of_the_project():
    for path in (ROOT / "trainer" / "sim").rglob("*.py"):
        for name in imported_modules(path):
            assert not name.startswith(".."), f"{path.name} imports {name}"
            assert name.split(".")[0] not in ("trainer", "backend"), f"{path.name} imports {name}"


def test_trainer_never_imports_backend():
    for path in (ROOT / "trainer").rglob("*.py"):
        for name in imported_modules(path):
            assert not name.startswith("backend"), f"{path} imports {name}"
