"""The layout of DESIGN.md, tested: who may import whom (by full module path, and between
irtrack's stage packages), no import cycle between modules nor loop between packages, no
source file over 500 lines, and each package importable with the packages it must not need
blocked (the core commands without the optional extras)."""

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("irtrack", "calibration", "controller", "synthetic_data")
MAX_LINES = 500

# module prefix -> the top-level packages it may import (besides its own)
ALLOWED = {
    "controller": set(),  # hardware-agnostic: numpy / scipy only
    "synthetic_data": {"irtrack"},  # stands in for hardware; uses irtrack's types
    "calibration": {"irtrack"},
    "calibration.demo": {"irtrack", "synthetic_data"},  # the --demo path renders a wand
    "irtrack": set(),  # the vision stages: images -> wing shape
    "irtrack.closedloop": {"synthetic_data", "controller", "calibration"},  # composes all four
    "irtrack.cli": {"synthetic_data", "controller", "calibration"},
}


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


MODULES = _modules()


def _imports(path: Path) -> set[str]:
    """Every project module that `path` imports, at any depth of the file (function-level
    imports included), resolved to the longest matching module name."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" for a in node.names] + [node.module]
        for name in names:
            parts = name.split(".")
            for k in range(len(parts), 0, -1):
                candidate = ".".join(parts[:k])
                if candidate in MODULES:
                    found.add(candidate)
                    break
    return found


GRAPH = {name: _imports(path) - {name} for name, path in MODULES.items()}


def _rule(module: str) -> tuple[str, set[str]]:
    """The most specific ALLOWED entry covering `module`."""
    best = max((p for p in ALLOWED if module == p or module.startswith(p + ".")), key=len)
    return best, ALLOWED[best]


def test_every_import_follows_the_dependency_direction():
    broken = []
    for module, deps in sorted(GRAPH.items()):
        rule, allowed = _rule(module)
        own = module.split(".")[0]
        for dep in sorted(deps):
            top = dep.split(".")[0]
            if top != own and top not in allowed:
                broken.append(f"{module} imports {dep} (rule '{rule}' allows {sorted(allowed)})")
    assert not broken, "\n".join(broken)


def test_no_import_cycle_between_modules():
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH[v]:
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

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_no_source_file_over_500_lines():
    long = {n: len(p.read_text().splitlines()) for n, p in MODULES.items()}
    assert not {n: k for n, k in long.items() if k > MAX_LINES}


# irtrack's stage packages -> the irtrack packages each may import (besides itself): a stage
# depends on the shared records and on the stages before it, never on a later one
STAGES = {
    "records": set(),  # the leaf: shared records
    "detect": {"records"},
    "triangulate": {"records"},
    "correspond": {"records", "triangulate"},
    "body": {"records"},
    "track": {"records", "correspond", "triangulate", "body"},
    "io": {"records", "detect"},
    "pipeline": {"records", "detect", "correspond", "triangulate", "track", "body", "io"},
    "bodies": {"records", "correspond", "triangulate", "track", "body", "io", "pipeline"},
    "links": {"records", "body", "bodies", "pipeline", "io"},
    "cameras": {"records", "detect", "pipeline", "io", "links"},
    "closedloop": {"records", "detect", "correspond", "triangulate", "track", "body", "bodies",
                   "pipeline", "io", "links", "cameras"},
    "cli": {"records", "detect", "correspond", "triangulate", "track", "body", "bodies",
            "pipeline", "io", "links", "cameras", "closedloop"},
}


def _package_graph(parent: str) -> dict[str, set[str]]:
    """The subpackages of `parent` -> the other subpackages of `parent` their modules import."""
    depth = parent.count(".") + 1
    subs = {n.split(".")[depth] for n in MODULES
            if n.startswith(parent + ".") and n.count(".") > depth - 1
            and (ROOT / Path(*n.split(".")[:depth + 1]) / "__init__.py").exists()}
    graph = {s: set() for s in subs}
    for module, deps in GRAPH.items():
        parts = module.split(".")
        if module.startswith(parent + ".") and len(parts) > depth and parts[depth] in subs:
            for dep in deps:
                d = dep.split(".")
                if dep.startswith(parent + ".") and len(d) > depth and d[depth] in subs:
                    if d[depth] != parts[depth]:
                        graph[parts[depth]].add(d[depth])
    return graph


def test_every_stage_package_has_a_rule_and_follows_it():
    graph = _package_graph("irtrack")
    missing = sorted(set(graph) - set(STAGES))
    assert not missing, f"irtrack packages without a rule in STAGES: {missing}"
    broken = [f"irtrack.{p} imports irtrack.{d} (allowed: {sorted(STAGES[p])})"
              for p, deps in sorted(graph.items()) for d in sorted(deps - STAGES[p])]
    assert not broken, "\n".join(broken)


def test_records_import_nothing_else_of_irtrack():
    outside = {f"{m} imports {d}" for m, deps in GRAPH.items() if m.startswith("irtrack.records")
               for d in deps if d.startswith("irtrack.") and not d.startswith("irtrack.records")}
    assert not outside


@pytest.mark.parametrize("parent", ["irtrack", "irtrack.closedloop"])
def test_no_import_loop_between_packages(parent):
    """A loop between packages (a imports b, b imports a, through any modules) is a failure
    even where no module cycle exists."""
    graph = _package_graph(parent)
    loops = []

    def walk(v, path):
        for w in sorted(graph[v]):
            if w in path:
                loops.append(path[path.index(w):] + [w])
            elif len(path) < len(graph):
                walk(w, path + [w])

    for v in sorted(graph):
        walk(v, [v])
    assert not loops, f"package-level loops under {parent}: {loops[:3]}"


@pytest.mark.medium
def test_the_core_commands_import_without_the_extras():
    """irtrack-run, -track, -serve, -calibrate, -synth (and irtrack-sweep's module, which asks
    for the extra in one line) import with Dask, bokeh and pypylon blocked (pyarrow stays:
    rerun-sdk, a core dependency, needs it too)."""
    code = textwrap.dedent("""
        import importlib, importlib.abc, sys
        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in {"dask", "distributed", "bokeh", "pypylon"}:
                    raise ImportError(f"{name} is an extra")
        sys.meta_path.insert(0, Block())
        for m in ("irtrack.cli.run", "irtrack.cli.track", "irtrack.cli.serve",
                  "irtrack.cli.sweep", "calibration.cli", "synthetic_data.cli"):
            importlib.import_module(m)
    """)
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]


def test_detection_and_the_closed_loop_have_their_own_subpackages():
    assert "irtrack.detect" in MODULES and "irtrack.closedloop" in MODULES
    flat = [n for n in MODULES if n.count(".") == 1 and n.startswith("irtrack.")]
    misplaced = [n for n in flat if n.split(".")[1] in {
        "segment", "windows", "tilewindows", "loop", "experiments", "closed_loop",
        "vision_sensor"}]
    assert not misplaced


BLOCKER = textwrap.dedent("""
    import importlib, importlib.abc, pkgutil, sys
    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in {blocked!r}:
                raise ImportError(f"{{name}} is blocked for this package")
    sys.meta_path.insert(0, Block())
    pkg = importlib.import_module({package!r})
    for info in pkgutil.walk_packages(pkg.__path__, {package!r} + "."):
        if not any(info.name == e or info.name.startswith(e + ".") for e in {exempt!r}):
            importlib.import_module(info.name)
""")


@pytest.mark.parametrize("package, blocked, exempt", [
    ("controller", {"irtrack", "synthetic_data", "calibration", "cv2", "rerun"}, set()),
    ("calibration", {"synthetic_data", "controller", "aniposelib"}, set()),
    ("synthetic_data", {"controller", "calibration", "aniposelib"}, set()),
    ("irtrack", {"synthetic_data", "calibration", "controller", "aniposelib"},
     {"irtrack.closedloop", "irtrack.cli"}),
])
@pytest.mark.medium
def test_package_imports_with_forbidden_packages_blocked(package, blocked, exempt):
    """Import-time check of the same rules (catches imports built at run time too)."""
    code = BLOCKER.format(blocked=sorted(blocked), package=package, exempt=sorted(exempt))
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]


CALIBRATE_BLOCKED = textwrap.dedent("""
    import sys
    class Block:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] == "synthetic_data":
                raise ImportError(f"blocked: {{name}}")
    sys.meta_path.insert(0, Block())
    from calibration.cli import main
    sys.exit(main({argv!r}))
""")


@pytest.mark.medium
def test_calibrating_from_files_never_needs_the_simulator():
    code = CALIBRATE_BLOCKED.format(argv=["--detections", "/nonexistent.csv", "-o",
                                          "/tmp/x.toml", "-q"])
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 2, run.stderr
    assert "cannot read sightings CSV" in run.stderr and "blocked" not in run.stderr


@pytest.mark.medium
def test_the_calibration_demo_is_the_one_path_that_renders():
    code = CALIBRATE_BLOCKED.format(argv=["--demo", "-o", "/tmp/x.toml", "-q"])
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert "blocked: synthetic_data" in run.stderr
