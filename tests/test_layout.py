"""The code's shape: no function in the package longer than 60 lines; one training loop."""

from __future__ import annotations

import ast

from tests.conftest import REPO

LONGEST = 60


def test_no_function_is_longer_than_60_lines():
    long = []
    for path in sorted((REPO / "ddpg_cli").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > LONGEST:
                    long.append(f"{path.relative_to(REPO)}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, "functions over 60 lines: " + "; ".join(long)


def _imports(path) -> set[str]:
    """Every module `path` imports, at its top or inside a function."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
    return names


def test_one_training_loop_and_no_import_cycle_between_run_and_population():
    train, population = REPO / "ddpg_cli" / "train.py", REPO / "ddpg_cli" / "population.py"
    assert "ddpg_cli.train" in _imports(population)
    assert "ddpg_cli.population" not in _imports(train)  # the population is built on the run
    loops = {
        p.name: [n.lineno for n in ast.walk(ast.parse(p.read_text())) if isinstance(n, ast.While)]
        for p in (train, population)
    }
    assert loops["population.py"] == [] and len(loops["train.py"]) == 1, loops
