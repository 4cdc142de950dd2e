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


def absolute(path: Path, name: str) -> str:
    """A relative import of ``path`` (e.g. ``.sim.env`` in trainer/train.py) made absolute."""
    level = len(name) - len(name.lstrip("."))
    if not level:
        return name
    package = path.relative_to(ROOT).parent.parts[: len(path.relative_to(ROOT).parts) - level]
    return ".".join([*package, name.lstrip(".")]).rstrip(".")


def test_outside_the_simulator_only_its_public_interface_is_imported():
    """trainer/ and backend/ import ``trainer.sim`` (its __init__'s names), never a module
    inside it: the simulator's modules can then be split or renamed without touching them."""
    import trainer.sim

    offenders = []
    for folder in ("trainer", "backend"):
        for path in (ROOT / folder).rglob("*.py"):
            if (ROOT / "trainer" / "sim") in path.parents:
                continue
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom):
                    module = absolute(path, "." * node.level + (node.module or ""))
                    if module.startswith("trainer.sim."):
                        offenders.append(f"{path.relative_to(ROOT)}: from {module}")
                    elif module == "trainer.sim":
                        missing = {a.name for a in node.names} - set(trainer.sim.__all__)
                        offenders += [
                            f"{path.relative_to(ROOT)}: {n} is not public" for n in missing
                        ]
                elif isinstance(node, ast.Import):
                    offenders += [
                        f"{path.relative_to(ROOT)}: import {a.name}"
                        for a in node.names
                        if a.name.startswith("trainer.sim.")
                    ]
    assert offenders == [], offenders


def test_the_simulator_s_modules_import_each_other_without_cycles():
    """Counting imports inside functions too: a deferred import hides a cycle, it does not
    remove it (datasets.py and soundspaces.py had one until resolve.py took their common
    caller)."""
    sim = ROOT / "trainer" / "sim"
    graph = {}
    for path in sim.glob("*.py"):
        here = f"trainer.sim.{path.stem}"
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
                targets.add(f"trainer.sim.{node.module.split('.')[0]}")
        graph[here] = targets - {"trainer.sim.__init__", here}
    graph.pop("trainer.sim.__init__")  # the package's public names import every module

    def cycle_from(start, node, seen):
        for nxt in graph.get(node, ()):
            if nxt == start:
                return [*seen, nxt]
            if nxt not in seen:
                found = cycle_from(start, nxt, [*seen, nxt])
                if found:
                    return found
        return None

    cycles = [c for m in sorted(graph) if (c := cycle_from(m, m, [m]))]
    assert not cycles, f"import cycle: {' -> '.join(cycles[0])}"
