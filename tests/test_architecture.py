"""The layout keeps its rules (docs/architecture.md): imports run one way — core <- adapters <-
service, SITL, tools — no package of airship_fc imports sitl or tools, and there is no cycle.

The rules are read from the source (every import statement, also those inside functions), so
a new import that breaks them fails here, whoever writes it."""

import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "airship_fc"

#: what each part of airship_fc may import from airship_fc (besides itself). A part is a
#: subpackage (core, sim, mavlink, ...) or a top-level module (errors, scenario, ...).
ALLOWED = {
    "errors": set(),
    "validate": {"errors"},
    "files": {"errors"},
    "console": set(),
    "progress": set(),
    "core": {"errors", "validate"},
    "runtime": {"errors", "validate"},
    "sim": {"core", "errors", "validate"},
    "airframe": {"core", "errors", "files", "validate"},
    "scenario": {"core", "sim", "airframe", "errors", "files", "validate"},
    "build": {"core", "sim", "scenario"},
    "mavlink": {"core", "runtime", "errors", "validate"},
    "telemetry": {"runtime", "errors", "validate"},
    "compiled": {"core", "sim"},
    "simulation": {"build", "compiled", "core", "sim", "scenario", "errors"},
    # sim: the scenario wind's deterministic part; campaign: --batch flies a campaign's draws
    "check_bounds": {"campaign", "core", "scenario", "sim", "simulation", "errors"},
    "analysis": {"build", "core", "simulation", "scenario", "mavlink", "telemetry", "errors", "validate"},
    "service": {"build", "core", "scenario", "mavlink", "telemetry", "runtime", "errors", "files", "validate"},
    "demo": {"analysis", "mavlink", "progress", "runtime", "scenario", "simulation", "errors"},
    "campaign": {"analysis", "core", "errors", "files", "progress", "scenario", "simulation", "validate"},
    "cli": {"analysis", "campaign", "check_bounds", "console", "core", "demo", "errors", "progress", "scenario",
            "service", "simulation"},
}


def _imports(path: Path) -> set[str]:
    """Every module name imported by a file (absolute imports; relative ones resolved)."""
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the file's package
                base = path.relative_to(ROOT).with_suffix("").parts[:-node.level]
                names.add(".".join(base + ((node.module,) if node.module else ())))
            elif node.module:
                names.add(node.module)
                names |= {f"{node.module}.{a.name}" for a in node.names}
    return names


def _part(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "airship_fc" and len(parts) > 1 else None


def _modules(folder: Path):
    return [p for p in folder.rglob("*.py") if p.name != "airship_dialect.py"]


def test_no_module_of_airship_fc_imports_sitl_or_tools():
    for path in _modules(PKG):
        bad = {n for n in _imports(path) if n.split(".")[0] in ("sitl", "tools", "tests")}
        assert not bad, (str(path.relative_to(ROOT)), bad)


def test_every_part_imports_only_what_its_layer_allows():
    seen_parts = set()
    for path in _modules(PKG):
        rel = path.relative_to(PKG)
        if rel.name == "__init__.py" and len(rel.parts) == 1:
            continue
        me = rel.parts[0].removesuffix(".py")
        seen_parts.add(me)
        assert me in ALLOWED, f"{rel}: a new part of airship_fc; give it a row in ALLOWED (and docs/architecture.md)"
        # the package's __version__ (airship_fc/__init__.py) is no layer: any part may read it
        used = {_part(n) for n in _imports(path)} - {None, me, "__version__"}
        assert used <= ALLOWED[me], (str(rel), sorted(used - ALLOWED[me]))
    assert seen_parts == set(ALLOWED), sorted(set(ALLOWED) - seen_parts)


def test_the_allowed_imports_have_no_cycle():
    state = {}

    def visit(part, trail):
        assert state.get(part) != "open", " -> ".join(trail + [part])
        if state.get(part) == "done":
            return
        state[part] = "open"
        for dep in ALLOWED[part]:
            visit(dep, trail + [part])
        state[part] = "done"

    for part in ALLOWED:
        visit(part, [])


def _module_files() -> dict[str, Path]:
    """Every module of airship_fc, sitl and tools by dotted name."""
    out = {}
    for top in ("airship_fc", "sitl", "tools"):
        for path in _modules(ROOT / top):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _file_graph() -> dict[str, set[str]]:
    """module -> the modules of ours it imports (a name imported from a module is that module;
    importing a package is importing its __init__)."""
    files = _module_files()
    graph = {}
    for name, path in files.items():
        deps = set()
        for imported in _imports(path):
            parts = imported.split(".")
            while parts and ".".join(parts) not in files:
                parts.pop()
            if parts and ".".join(parts) != name:
                deps.add(".".join(parts))
        graph[name] = deps
    return graph


def test_no_two_files_import_each_other_even_through_others():
    """The file-level graph has no cycle (the part-level table above cannot see two files of
    one part importing each other): every strongly connected component is a single file."""
    graph = _file_graph()
    index, low, on_stack, stack, cycles, counter = {}, {}, set(), [], [], [0]

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, cycles
    assert graph["airship_fc.service.service"] and "airship_fc.core.step" in graph["airship_fc.core.controller"]


def test_sitl_uses_the_model_never_the_service_and_tools_are_leaves():
    for path in _modules(ROOT / "sitl"):
        names = _imports(path)
        assert not {n for n in names if n.startswith(("airship_fc.service", "tools"))}, (path, names)
    for path in _modules(ROOT / "sitl") + _modules(PKG):
        assert not {n for n in _imports(path) if n.split(".")[0] == "tools"}, path


def test_core_imports_no_io_library():
    io = {"pymavlink", "zenoh", "matplotlib", "socket", "asyncio", "subprocess", "logging", "threading"}
    for path in _modules(PKG / "core"):
        roots = {n.split(".")[0] for n in _imports(path)}
        assert not roots & io, (path, roots & io)


def test_only_the_adapters_import_pymavlink_and_zenoh():
    for path in _modules(PKG):
        roots = {n.split(".")[0] for n in _imports(path)}
        part = path.relative_to(PKG).parts[0]
        if "pymavlink" in roots:
            assert part == "mavlink", path
        if "zenoh" in roots:
            assert path.name == "zenoh_bus.py", path


def test_library_code_reports_through_logging_not_print():
    """Diagnostics go through ``logging``; only entry points and tools print (results to
    stdout, or the one-line error of airship_fc.console)."""
    printing = {"cli.py", "console.py", "demo.py", "dialect.py", "service.py"}
    for path in _modules(PKG):
        tree = ast.parse(path.read_text())
        calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "print"]
        if path.name not in printing:
            assert not calls, f"{path.relative_to(ROOT)}: print() in library code; use logging"


def _map_files() -> tuple[set, set]:
    """(the .py files the map in docs/architecture.md names, the .py files there are)."""
    import re
    text = (ROOT / "docs" / "architecture.md").read_text()
    named = set(re.findall(r"\b([a-z_][a-z0-9_]*\.py)\b", text))
    there = {p.name for top in ("airship_fc", "sitl", "tools") for p in (ROOT / top).rglob("*.py")
             if p.name != "__init__.py" and "__pycache__" not in p.parts}
    return named, there


def test_the_map_names_every_file_and_no_file_that_is_gone():
    """docs/architecture.md is the map a newcomer reads first: every module is on it, and it
    names none that no longer exists (a rename is a change of the map)."""
    named, there = _map_files()
    assert not there - named, f"files missing from docs/architecture.md: {sorted(there - named)}"
    tests = {p.name for p in (ROOT / "tests").glob("*.py")}
    assert not named - there - tests - {"__main__.py", "setup.py"}, \
        f"docs/architecture.md names files that do not exist: {sorted(named - there - tests)}"
