"""The project's imports go one way: each layer imports only from itself and the layers below.

vibrobot_env -> agents.evaluation (rollout, metrics, scenarios) -> agents.controllers ->
agents.rl -> agents.benchmarking -> agents.distributed -> agents.study -> vibrobot_cli.

Every import of every module is read with ``ast``, at module level and inside functions, so a
function-local import cannot hide a cycle.  A function-local project import in ``agents/`` is
allowed only when it defers an optional heavy dependency (the imported module imports torch,
SB3, Ray, matplotlib or rliable at module level) and says so in a comment; so must every
function-local import of those dependencies.
"""

from __future__ import annotations

import ast
import io
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("vibrobot_env", "agents", "vibrobot_cli")

#: Bottom to top.  A module belongs to the longest prefix that names it.
LAYERS = (
    "vibrobot_env",
    "agents.evaluation",
    "agents.controllers",
    "agents.rl",
    "agents.benchmarking",
    "agents.distributed",
    "agents.study",
    "agents",  # the package itself and its former flat modules (re-exports only)
    "vibrobot_cli",
)
#: The optional dependencies a function-local import may defer.
HEAVY = ("torch", "stable_baselines3", "sb3_contrib", "ray", "matplotlib", "rliable")


def module_files() -> dict[str, Path]:
    files = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            files[name] = path
    return files


MODULES = module_files()


def layer(module: str) -> int:
    matches = [i for i, prefix in enumerate(LAYERS) if module == prefix or module.startswith(prefix + ".")]
    return max(matches, key=lambda i: len(LAYERS[i]))


def imports(module: str) -> list[tuple[str, ast.stmt, bool]]:
    """(imported name, statement, inside a function) for every import of ``module``; a
    ``from X import Y`` of a submodule ``X.Y`` counts as an import of ``X.Y``."""
    tree = ast.parse(MODULES[module].read_text())
    is_package = MODULES[module].name == "__init__.py"
    found: list[tuple[str, ast.stmt, bool]] = []

    def visit(node: ast.AST, local: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = local or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.Import):
                found.extend((alias.name, child, inner) for alias in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    parts = module.split(".")[: len(module.split(".")) - child.level + is_package]
                    base = ".".join([*parts, base] if base else parts)
                for alias in child.names:
                    sub = f"{base}.{alias.name}"
                    found.append((sub if sub in MODULES else base, child, inner))
            visit(child, inner)

    visit(tree, False)
    return found


def project(name: str) -> str | None:
    """The project module ``name`` refers to (itself or its closest parent), or None."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def heavy_at_import() -> set[str]:
    """The project modules whose module-level imports (transitively) pull in a heavy dependency."""
    edges = {m: {n for n, _, local in imports(m) if not local} for m in MODULES}
    heavy = {m for m, names in edges.items() if any(n.split(".")[0] in HEAVY for n in names)}
    changed = True
    while changed:
        changed = False
        for m, names in edges.items():
            if m not in heavy and any(project(n) in heavy for n in names if project(n)):
                heavy.add(m)
                changed = True
    return heavy


def commented(module: str, stmt: ast.stmt) -> bool:
    """A comment on one of the statement's lines, or above it on a line of its run of
    consecutive imports (one comment may cover ``import matplotlib`` and ``pyplot``)."""
    source = MODULES[module].read_text()
    comments = {
        tok.start[0]
        for tok in tokenize.generate_tokens(io.StringIO(source).readline)
        if tok.type == tokenize.COMMENT
    }
    import_lines = {
        line
        for node in ast.walk(ast.parse(source))
        if isinstance(node, ast.Import | ast.ImportFrom)
        for line in range(node.lineno, node.end_lineno + 1)
    }
    if any(line in comments for line in range(stmt.lineno, stmt.end_lineno + 1)):
        return True
    line = stmt.lineno - 1
    while line in import_lines and line not in comments:
        line -= 1
    return line in comments


def test_layers_are_known():
    assert MODULES, "no modules found"
    for module in MODULES:
        assert layer(module) >= 0


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_go_down(module):
    upward = [
        (name, stmt.lineno)
        for name, stmt, _ in imports(module)
        if project(name) and layer(project(name)) > layer(module)
    ]
    assert not upward, f"{module} ({LAYERS[layer(module)]}) imports from a higher layer: {upward}"


def test_no_import_cycle():
    """No cycle among the agents and CLI modules, counting function-local imports."""
    graph = {
        m: {project(n) for n, _, _ in imports(m) if project(n) and project(n) != m}
        for m in MODULES
        if not m.startswith("vibrobot_env")
    }
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                cycle = [*path[path.index(n) :], n]
                pytest.fail(f"import cycle: {' -> '.join(cycle)}")
            if n not in state:
                visit(n)
        path.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_function_local_imports_only_defer_heavy_dependencies():
    heavy = heavy_at_import()
    bad, silent = [], []
    for module in sorted(m for m in MODULES if m.startswith("agents")):
        for name, stmt, local in imports(module):
            if not local:
                continue
            where = f"{module}:{stmt.lineno} ({name})"
            target = project(name)
            if target is not None and target not in heavy:
                bad.append(where)
            elif (target is not None or name.split(".")[0] in HEAVY) and not commented(module, stmt):
                silent.append(where)
    assert not bad, f"function-local project imports of light modules (import them at the top): {bad}"
    assert not silent, f"function-local imports of heavy dependencies without a comment: {silent}"
