"""No import circle among the project's modules (issue 20): `services/cli.py` <-> `launcher.py` <->
`mission_cmd.py` was one, hidden in imports inside functions.

Every import statement of common/ and services/ counts, at module level or inside a function; an
import of a package counts as an import of its ``__init__``. The strongly connected components of
that graph must all be single modules.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "services")


def module_files() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    tree = ast.parse(path.read_text())
    is_pkg = path.name == "__init__.py"
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".") if is_pkg else name.split(".")[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:  # `import a.b.c` of a function or class name: its module
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph.get(nxt, ())))))
                elif nxt in on_stack:
                    low[v] = min(low[v], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_the_cycle_finder_sees_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_in_common_and_services():
    files = module_files()
    known = set(files)
    graph = {name: imports_of(name, path, known) for name, path in files.items()}
    assert "services.launcher" in graph["services.cli"]  # the parser sees imports inside functions
    found = cycles(graph)
    assert not found, "import circles:\n" + "\n".join(" <-> ".join(c) for c in found)


PROCESSES = ("services.simulator", "services.bridge", "services.planner", "services.perception",
             "services.follower")
COMMANDS = ("services.cli", "services.launcher", "services.mission_cmd", "services.sweep", "services.bench")


def _graph() -> dict[str, set[str]]:
    files = module_files()
    known = set(files)
    return {name: imports_of(name, path, known) for name, path in files.items()}


def test_no_process_imports_the_command_line():
    """The processes (simulator, bridge, ...) take the mission options from `services.mission_options`
    and write their outputs with `services.output_files`; no process imports a `mada` command module
    (the CLI, `mada up`, `mada mission`, `mada sweep`, `mada bench`)."""
    graph = _graph()
    processes = [name for name in graph if name.startswith(PROCESSES)]
    assert len(processes) >= 10  # every module of the five process folders
    for name in processes:
        assert not graph[name] & set(COMMANDS), (name, sorted(graph[name] & set(COMMANDS)))


def test_the_shared_skeleton_imports_no_process():
    """`step_service` (the template), `mission_host`, `service_config` and `service_base` sit below the
    processes: they import none of them (so a process module never pulls in another)."""
    graph = _graph()
    for name in ("services.step_service", "services.mission_host", "services.service_config",
                 "services.service_base", "services.checkpoint", "services.lockstep"):
        assert not {t for t in graph[name] if t.startswith(PROCESSES)}, name
    for name in ("services.perception.service", "services.planner.service", "services.follower.service"):
        assert "services.step_service" in graph[name], name
    for name in ("services.simulator.service", "services.bridge.service"):
        assert "services.mission_host" in graph[name], name
