"""Tests of vibrobot_env.paper.comparison and its table and plot: the exact steady-state map
against the averaged theory; and the layering that keeps the two apart (the exact map does not
import the averaged theory, the paper package sits above both)."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import pytest

from vibrobot_env.exact_map import exact_velocity_map
from vibrobot_env.paper import compare_with_averaged, comparison_markdown, plot_exact_vs_averaged

PACKAGE = Path(__file__).resolve().parents[1] / "vibrobot_env"


@pytest.fixture(scope="module")
def vmap():
    return exact_velocity_map()


def test_compare_with_averaged(vmap):
    rows = compare_with_averaged(vmap, [0.0, math.pi / 2, math.pi])
    assert len(rows) == 6
    at0 = [r for r in rows if r["phi0"] == 0.0]
    assert all(math.isnan(r["v_averaged"]) for r in at0)  # no averaged steady state at 0
    for r in rows:
        assert r["v_exact"] == vmap.velocity(r["phi0"], r["sign"])
    table = comparison_markdown(rows)
    assert table.count("\n") == len(rows) + 1 and "π/2" in table


def test_plot(vmap):
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    assert plot_exact_vs_averaged(ax, vmap, n_points=40) is ax
    assert plot_exact_vs_averaged(ax, vmap, quantity="amplitude", n_points=40) is ax
    with pytest.raises(ValueError, match="quantity"):
        plot_exact_vs_averaged(ax, vmap, quantity="nope")
    plt.close(fig)


def imported_modules(path: Path) -> set[str]:
    """Every module a source file imports (absolute imports, at any depth of the file)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", sorted((PACKAGE / "exact_map").glob("*.py")), ids=lambda p: p.name)
def test_exact_map_does_not_import_the_averaged_theory_or_the_paper(path):
    bad = {
        m
        for m in imported_modules(path)
        if m.startswith(("vibrobot_env.averaged", "vibrobot_env.paper", "vibrobot_env.envs"))
    }
    assert not bad, f"{path.name} imports {sorted(bad)}"
