"""No module-level mutable state in `common/` (STYLE.md 3; issue 20): caches belong to their owners.

An AST scan of every module: a module-level assignment of a dict, list or set (a display, a
comprehension or a call of dict/list/set/OrderedDict/defaultdict/deque/Counter), and every `global`
statement, are offenders. Constants are tuples, frozensets, read-only mappings (MappingProxyType),
numbers, strings, frozen dataclasses and numpy arrays made read-only (`common.cells.read_only`);
a module-level numpy call (``np.ones(...)``) is a writeable array, an offender. ``__all__`` is a list
by convention. The registries
(`common.registry.Registry`) are filled once, while their package is imported, and refuse a name
twice: declarations, not state.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_MUTABLE_CALLS = {"dict", "list", "set", "OrderedDict", "defaultdict", "deque", "Counter", "bytearray"}


def _mutable(value: ast.expr | None) -> bool:
    if isinstance(value, ast.Dict | ast.List | ast.Set | ast.DictComp | ast.ListComp | ast.SetComp):
        return True
    if isinstance(value, ast.Call):
        f = value.func
        name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
        if name == "read_only":  # common.cells.read_only: the array is no longer writeable
            return False
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id in ("np", "numpy"):
            return True  # a numpy array (np.ones, np.array, ...), writeable
        return name in _MUTABLE_CALLS
    return False


def offenders(source: str, name: str) -> list[str]:
    """``name:line what`` for each module-level mutable assignment and each `global` statement."""
    tree = ast.parse(source)
    found = []
    for node in tree.body:  # module level only (class bodies and functions are not module state)
        targets: list[ast.expr] = []
        if isinstance(node, ast.Assign):
            targets, value = node.targets, node.value
        elif isinstance(node, ast.AnnAssign):
            targets, value = [node.target], node.value
        else:
            continue
        if _mutable(value) and not (len(targets) == 1 and ast.unparse(targets[0]) == "__all__"):
            names = ", ".join(ast.unparse(t) for t in targets)
            found.append(f"{name}:{node.lineno} {names} = {ast.unparse(value)[:40]}")
    for node in ast.walk(tree):
        if isinstance(node, ast.Global):
            found.append(f"{name}:{node.lineno} global {', '.join(node.names)}")
    return found


@pytest.mark.parametrize(
    "source,expected",
    [("A = {}", 1), ("A: dict[str, int] = dict()", 1), ("A = [x for x in ()]", 1),
     ("from collections import OrderedDict\nA = OrderedDict()", 1), ("def f():\n    global A\n", 1),
     ("A = (1, 2)", 0), ("A = frozenset({1})", 0), ("def f():\n    a = []\n", 0),
     ("class C:\n    a = {}\n", 0), ("__all__ = ['f']", 0),
     ("import numpy as np\nA = np.ones((3, 3), dtype=bool)", 1), ("A = np.array([1, 2])", 1),
     ("A = read_only(np.ones(3))", 0), ("A = np.pi", 0)],
)
def test_the_scanner_sees_each_spelling(source, expected):
    assert len(offenders(source, "probe")) == expected


def test_common_has_no_module_level_mutable_state():
    found = []
    for path in sorted((ROOT / "common").rglob("*.py")):
        found += offenders(path.read_text(), str(path.relative_to(ROOT)))
    assert not found, "module-level mutable state in common/:\n" + "\n".join(found)
