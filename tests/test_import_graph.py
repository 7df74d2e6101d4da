"""No import circle among the project's modules (issue 20): `services/commands/cli.py` <-> `launcher.py`
<-> `mission_cmd.py` was one, hidden in imports inside functions. And the three groups of `services/`
stay layered: the processes and the commands import the runtime; no process imports a command, no
command imports a process (`mada up` starts them as programs), the runtime imports neither.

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
    # the parser sees imports inside functions
    assert "services.commands.launcher" in graph["services.commands.cli"]
    found = cycles(graph)
    assert not found, "import circles:\n" + "\n".join(" <-> ".join(c) for c in found)


PROCESSES = ("services.simulator", "services.bridge", "services.planner", "services.perception",
             "services.follower")
COMMANDS = "services.commands"  # the `mada` command line: cli, mission_cmd, launcher, sweep, bench, ...
RUNTIME = "services.runtime"  # what every process shares


def _graph() -> dict[str, set[str]]:
    files = module_files()
    known = set(files)
    return {name: imports_of(name, path, known) for name, path in files.items()}


def _in(name: str, package: str | tuple[str, ...]) -> bool:
    packages = (package,) if isinstance(package, str) else package
    return any(name == p or name.startswith(p + ".") for p in packages)


def test_the_three_groups_are_where_the_rules_look():
    """The rules below name the processes, the commands and the runtime by package: each holds the
    modules it should (an empty group would pass every rule)."""
    graph = _graph()
    assert {"services.commands.cli", "services.commands.launcher", "services.commands.mission_cmd",
            "services.commands.sweep", "services.commands.bench"} <= set(graph)
    assert {"services.runtime.node", "services.runtime.step_service", "services.runtime.mission_host",
            "services.runtime.service_config", "services.runtime.service_base", "services.runtime.checkpoint",
            "services.runtime.lockstep", "services.runtime.mission_options",
            "services.runtime.output_files"} <= set(graph)
    top = {name for name in graph if name.count(".") == 1 and name.startswith("services.")}
    assert top == {*PROCESSES, COMMANDS, RUNTIME, "services.viz"}, sorted(top)  # no loose module


def test_no_process_imports_the_command_line():
    """The processes (simulator, bridge, ...) take the mission options from
    `services.runtime.mission_options` and write their outputs with `services.runtime.output_files`; no
    process imports a `mada` command module (`services.commands`: the CLI, `mada up`, `mada mission`,
    `mada sweep`, `mada bench`, their progress lines, ...)."""
    graph = _graph()
    processes = [name for name in graph if _in(name, PROCESSES)]
    assert len(processes) >= 10  # every module of the five process folders
    for name in processes:
        bad = {t for t in graph[name] if _in(t, COMMANDS)}
        assert not bad, (name, sorted(bad))


def test_the_shared_runtime_imports_no_process_and_no_command():
    """The runtime (`step_service`, the template; `mission_host`, `service_config`, `service_base`,
    `checkpoint`, `lockstep`, ...) sits below the processes and the commands: it imports none of them
    (so a process module never pulls in another, nor the command line)."""
    graph = _graph()
    runtime = [name for name in graph if _in(name, RUNTIME)]
    for name in runtime:
        bad = {t for t in graph[name] if _in(t, (*PROCESSES, COMMANDS))}
        assert not bad, (name, sorted(bad))
    for name in ("services.perception.service", "services.planner.service", "services.follower.service"):
        assert "services.runtime.step_service" in graph[name], name
    for name in ("services.simulator.service", "services.bridge.service"):
        assert "services.runtime.mission_host" in graph[name], name


def test_no_command_imports_a_process_and_viz_imports_neither():
    """`mada up` starts the processes as programs (``python -m services.<name>``), it never imports
    them; the Rerun / figure adapter (`services.viz`) imports no process and no command."""
    graph = _graph()
    for name in graph:
        if _in(name, COMMANDS):
            bad = {t for t in graph[name] if _in(t, PROCESSES)}
        elif _in(name, "services.viz"):
            bad = {t for t in graph[name] if _in(t, (*PROCESSES, COMMANDS))}
        else:
            continue
        assert not bad, (name, sorted(bad))
