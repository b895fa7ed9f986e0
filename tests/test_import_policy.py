"""Imports say what a module depends on: no package import hides inside a function body.

The layer contract (tests/test_import_contract.py) sees function-body imports too; this test keeps
them rare so that a module's dependencies can be read from its head.  Two kinds stay lazy:

* heavy optional libraries (matplotlib, numba, dask/distributed, findiff/sympy, pyamg), each with a
  comment on the import's line or the line above saying why;
* in the few modules whose docstring says they import only the standard library at top level: the
  ``fpe`` dispatcher (``fpe.app.cli``), which loads a command's modules only when that command runs so
  that ``fpe --help`` and ``fpe info`` start in a fraction of a second, and the sweep modules, which a
  spawned worker imports before it pins its BLAS threads.

Any other lazy import carries ``# lazy:`` and its reason on its line.
"""

import ast
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SOURCES = sorted([*ROOT.joinpath("fpe").rglob("*.py"), *ROOT.joinpath("langevin_check").rglob("*.py")])
HEAVY = {"matplotlib", "numba", "dask", "distributed", "findiff", "sympy", "pyamg"}
STDLIB_ONLY = "only the standard library"


def _function_body_imports(path):
    tree = ast.parse(path.read_text())
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    yield node, node.names[0].name, 0
                elif isinstance(node, ast.ImportFrom):
                    yield node, node.module or "", node.level


def _declares_stdlib_only(path):
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    return STDLIB_ONLY in " ".join(doc.split()).lower()


def _violations(path):
    lines = path.read_text().splitlines()
    if _declares_stdlib_only(path):
        return
    for node, module, level in _function_body_imports(path):
        root = module.split(".")[0]
        where = f"{path.name}:{node.lineno}"
        if "# lazy:" in lines[node.lineno - 1]:
            continue
        if level or root in {"fpe", "langevin_check"}:
            yield f"{where}: package import {'.' * level}{module} inside a function"
        elif root in HEAVY:
            context = lines[node.lineno - 1] + (lines[node.lineno - 2] if node.lineno > 1 else "")
            if "#" not in context:
                yield f"{where}: lazy import of {module} without a comment saying why"
        elif root not in sys.stdlib_module_names:
            yield f"{where}: third-party import {module} inside a function (not a heavy optional library)"


@pytest.mark.parametrize("path", SOURCES, ids=[str(p.relative_to(ROOT)) for p in SOURCES])
def test_no_hidden_imports(path):
    problems = list(_violations(path))
    assert not problems, "\n".join(problems)


def test_the_policy_catches_hidden_imports(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from fpe.engine import grid\n    import numba\n    import scipy\n"
                      "    import json  # stdlib is fine\n    return grid\n")
    problems = list(_violations(module))
    assert len(problems) == 3, problems
