"""The package's rooms follow the data flow: no module imports a room above its own (docs/package.md)."""

import ast
from pathlib import Path

import pytest

import xuav_jax

ROOT = Path(xuav_jax.__file__).parent
LEVELS = [
    ("ground floor", {"errors", "tree", "files", "signals", "machine", "compile_cache", "parallel", "cli", "_quiet", "__init__"}),
    ("scenes", {"scenes"}),
    ("sim", {"sim"}),
    ("sac", {"sac"}),
    ("config", {"config"}),
    ("flight", {"flight"}),
    ("explain", {"explain"}),
    ("report", {"report"}),
    ("interop and deploy", {"interop", "deploy"}),
    ("release", {"release"}),
    ("commands", {"train", "eval"}),
]
COMMANDS = {"__main__"}  # a room's command module (python -m xuav_jax.<room>[.<part>]) sits on top


def level(module: str) -> int:
    """The level of ``xuav_jax.<module...>`` (its first component; a room's ``__main__`` is a command)."""
    parts = module.split(".")
    if parts[-1] in COMMANDS:
        return len(LEVELS) - 1
    for i, (_, names) in enumerate(LEVELS):
        if parts[0] in names:
            return i
    raise AssertionError(f"xuav_jax.{module} is in no room of tests/test_layout.py's LEVELS: add it")


def imports(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("xuav_jax"):
            mods = [node.module] if node.module != "xuav_jax" else [f"xuav_jax.{a.name}" for a in node.names]
            yield node.lineno, mods
        elif isinstance(node, ast.Import):
            yield node.lineno, [a.name for a in node.names if a.name.startswith("xuav_jax.")]


def test_no_import_points_up_a_level():
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        module = ".".join(rel.parts)
        own = level(module)
        for line, mods in imports(path):
            for m in mods:
                target = m.removeprefix("xuav_jax").lstrip(".") or "__init__"
                if level(target) > own:
                    bad.append(f"xuav_jax/{rel}.py:{line} ({LEVELS[own][0]}) imports {m} ({LEVELS[level(target)][0]})")
    assert not bad, "imports that point up a level:\n" + "\n".join(bad)


def arrows_pointing_up() -> dict[tuple[str, str], list[str]]:
    """Room -> room imports that point up, a room's command modules (``__main__``, ``trust``)
    counted in their room: ``{(room, room above): ["module:line", ...]}``."""
    def room_level(module: str) -> int:
        first = module.split(".")[0]
        return next(i for i, (_, names) in enumerate(LEVELS) if first in names)

    arrows = {}
    for path in sorted(ROOT.rglob("*.py")):
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        for line, mods in imports(path):
            for m in mods:
                target = m.removeprefix("xuav_jax").lstrip(".") or "__init__"
                if room_level(target) > room_level(module):
                    arrows.setdefault((module.split(".")[0], target.split(".")[0]), []).append(f"{module}:{line}")
    return arrows


def test_at_most_two_arrows_point_up():
    arrows = arrows_pointing_up()
    assert len(arrows) <= 2, "\n".join(f"{a} -> {b}: {', '.join(where)}" for (a, b), where in arrows.items())


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports (at any depth of its code, a function's imports included;
    ``from xuav_jax.room import module`` is an import of the module, not of the room's ``__init__``)."""
    modules = {".".join(p.relative_to(ROOT).with_suffix("").parts) for p in ROOT.rglob("*.py")}

    def resolve(name: str) -> str | None:
        name = name.removeprefix("xuav_jax").lstrip(".")
        return next((m for m in (name, f"{name}.__init__" if name else "__init__") if m in modules), None)

    graph = {}
    for path in sorted(ROOT.rglob("*.py")):
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("xuav_jax"):
                # ``from pkg import mod`` imports mod; ``from mod import name`` imports mod
                names = [f"{node.module}.{a.name}" if resolve(f"{node.module}.{a.name}") else node.module for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names if a.name.startswith("xuav_jax.")]
            else:
                continue
            targets |= {t for t in map(resolve, names) if t is not None}
        graph[module] = targets - {module}
    return graph


def test_no_import_cycles():
    """No chain of imports leads a module back to itself (Tarjan's strongly connected components)."""
    graph, index, low, stack, cycles = import_graph(), {}, {}, [], []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = [stack.pop()]
            while component[-1] != v:
                component.append(stack.pop())
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_flight_reaches_sac_only_to_load_a_policy():
    """``flight/`` flies and records: of ``sac/`` it imports only the policy loader, in ``flight/policy.py``."""
    bad = [f"flight.{m.split('.', 1)[1]} imports {t}" for m, targets in import_graph().items() if m.startswith("flight.")
           for t in targets if t.startswith("sac.") and not (m == "flight.policy" and t in ("sac.__init__", "sac.checkpoint"))]
    assert not bad, "\n".join(bad)


MAX_LINES = 500


def test_no_package_file_over_500_lines():
    long = [f"xuav_jax/{p.relative_to(ROOT)}: {n} lines" for p in sorted(ROOT.rglob("*.py"))
            if (n := len(p.read_text().splitlines())) > MAX_LINES]
    assert not long, f"package files over {MAX_LINES} lines (split them by job):\n" + "\n".join(long)


MAX_FUNCTION_LINES = 120


def test_no_package_function_over_120_lines():
    """A function a reader follows in one sitting: the trainer is a program object of short
    methods (``sac/training.py``), not one 290-line closure."""
    long = [f"xuav_jax/{p.relative_to(ROOT)}:{node.lineno} {node.name}: {node.end_lineno - node.lineno + 1} lines"
            for p in sorted(ROOT.rglob("*.py")) for node in ast.walk(ast.parse(p.read_text()))
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES]
    assert not long, f"package functions over {MAX_FUNCTION_LINES} lines (split them into named parts):\n" + "\n".join(long)


def test_library_modules_neither_print_nor_parse():
    """A module of a room (``scenes/`` .. ``release/``) that is not its command (``__main__``) calls
    no ``print`` and imports no argparse (docs/package.md); the ground floor (``signals`` reports a
    stop in one line) and the commands are the floors that may."""
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        if len(rel.parts) == 1 or rel.parts[-1] == "__main__":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
                bad.append(f"xuav_jax/{rel}.py:{node.lineno} prints")
            if isinstance(node, (ast.Import, ast.ImportFrom)) and any(
                    a.name == "argparse" for a in node.names) or (isinstance(node, ast.ImportFrom) and node.module == "argparse"):
                bad.append(f"xuav_jax/{rel}.py:{node.lineno} imports argparse")
    assert not bad, "library modules that print or parse:\n" + "\n".join(bad)


def _marks_slow(decorators) -> bool:
    return any("slow" in ast.unparse(d) for d in decorators)


def test_fast_tests_import_no_experiments():
    """``experiments/`` is research (docs/experiments.md): a test that imports it is ``slow``
    (its module's ``pytestmark``, or the test's own mark for an import inside it), so
    ``make test-fast`` never loads a research script."""
    bad = []
    for path in sorted(Path(__file__).parent.glob("test_*.py")):
        module = ast.parse(path.read_text())
        slow_module = any(isinstance(n, ast.Assign) and any(getattr(t, "id", "") == "pytestmark" for t in n.targets)
                          and "slow" in ast.unparse(n.value) for n in module.body)

        def visit(node, slow):
            for child in ast.iter_child_nodes(node):
                inner = slow or isinstance(child, (ast.FunctionDef, ast.ClassDef)) and _marks_slow(child.decorator_list)
                names = ([a.name for a in child.names] if isinstance(child, ast.Import)
                         else [child.module or ""] if isinstance(child, ast.ImportFrom) else [])
                if any(n == "experiments" or n.startswith("experiments.") for n in names) and not inner:
                    bad.append(f"tests/{path.name}:{child.lineno}")
                visit(child, inner)

        visit(module, slow_module)
    assert not bad, "fast tests that import experiments/ (mark them slow, or test package code):\n" + "\n".join(bad)
