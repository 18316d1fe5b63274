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


LONGEST_CLASS = 160  # "about 150": the fused and stacked engines are 153 and 156


def test_no_class_is_longer_than_about_150_lines():
    long = []
    for path in sorted((REPO / "ddpg_cli").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and node.end_lineno - node.lineno + 1 > LONGEST_CLASS:
                long.append(f"{path.relative_to(REPO)}:{node.lineno} {node.name}")
    assert not long, f"classes over {LONGEST_CLASS} lines: " + "; ".join(long)


def _module_name(path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_no_import_cycle_in_the_package():
    """Modules import in one direction, lazy imports inside functions included (plot and
    table1 once imported each other)."""
    paths = sorted((REPO / "ddpg_cli").rglob("*.py"))
    modules = {_module_name(p) for p in paths}
    graph = {}
    for path in paths:
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("ddpg_cli"):
                # `from ddpg_cli import table1` imports the module ddpg_cli.table1
                named = {f"{node.module}.{a.name}" for a in node.names} & modules
                deps |= named or {node.module}
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name.startswith("ddpg_cli")}
        graph[_module_name(path)] = deps - {_module_name(path)}
    cycles = []

    def visit(module, trail):
        for dep in sorted(graph.get(module, ())):
            if dep in trail:
                cycles.append(" -> ".join([*trail[trail.index(dep) :], dep]))
            elif dep not in done:
                visit(dep, [*trail, dep])
        done.add(module)

    done: set[str] = set()
    for module in sorted(graph):
        if module not in done:
            visit(module, [module])
    assert not cycles, "import cycles: " + "; ".join(sorted(set(cycles)))
