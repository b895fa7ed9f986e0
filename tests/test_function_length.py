"""No function in fpe/ or langevin_check/ grows past ~120 lines without saying why.

Long functions hide several responsibilities; the limit keeps each one readable on a screen or two.
A function may exceed it only if its docstring explains why, with the words "long because".
"""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SOURCES = sorted([*ROOT.joinpath("fpe").rglob("*.py"), *ROOT.joinpath("langevin_check").rglob("*.py")])
LIMIT = 120  # lines, docstring included


def _too_long(path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            if length > LIMIT and "long because" not in (ast.get_docstring(node) or ""):
                yield f"{path.name}:{node.lineno} {node.name} has {length} lines (limit {LIMIT})"


@pytest.mark.parametrize("path", SOURCES, ids=[str(p.relative_to(ROOT)) for p in SOURCES])
def test_functions_fit_the_limit(path):
    problems = list(_too_long(path))
    assert not problems, "\n".join(problems)


def test_the_limit_catches_a_long_function(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("def f():\n" + "    x = 1\n" * LIMIT + "    return x\n")
    assert list(_too_long(module))
