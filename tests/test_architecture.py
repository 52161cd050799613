"""The package's layers point one way: every import goes down the table below or stays in
its own layer, there is no import cycle, and every module imports on its own.

The table is the architecture of the README: leaves, geometry and metrics, the config,
the simulator, the task layer, the scenarios, observation and rewards, the engine, the
interfaces, the policies, training, and the application on top.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Lowest layer first; a module belongs to the first entry that is it or its package.
LAYERS = (
    ("flockenv.threads",),
    ("flockenv.jit", "flockenv.provenance", "flockenv.plots"),
    ("flockenv.geometry", "flockenv.metrics"),
    ("flockenv.task",),
    ("flockenv.scenarios",),
    ("flockenv.config",),
    ("flockenv.sim", "flockenv.reference"),
    ("flockenv.observation", "flockenv.rewards"),
    ("flockenv.engine",),
    ("flockenv.scoring",),
    ("flockenv.flock_env", "flockenv.vector", "flockenv.rollout", "flockenv.render",
     "flockenv.docs", "flockenv.progress"),
    ("flockenv.baselines",),
    ("flockenv.training",),
    ("flockenv.evaluation",),
    ("flockenv.benchmark",),
    ("flockenv.tuning",),
    ("flockenv.app",),
    ("flockenv.__main__",),
)

#: Where each installed package's files live in the repository.
SOURCES = {"flockenv": ROOT / "flockenv", "flockenv.baselines": ROOT / "baselines",
           "flockenv.training": ROOT / "training"}


def _modules() -> dict[str, Path]:
    """Every module of the package: dotted name -> file."""
    out = {}
    for package, folder in SOURCES.items():
        for path in folder.rglob("*.py"):
            rel = path.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([package, *parts])] = path
    return out


MODULES = _modules()


def layer(module: str) -> int:
    for i, names in enumerate(LAYERS):
        if any(module == n or module.startswith(n + ".") for n in names):
            return i
    raise AssertionError(f"{module} is in no layer of the table: add it")


def _resolve(name: str) -> str | None:
    """The package module an imported name refers to (the longest known prefix)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def imports(module: str) -> set[str]:
    """Package modules ``module`` imports anywhere in its file (lazy imports count)."""
    tree = ast.parse(MODULES[module].read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # ``from pkg import sub`` depends on the module ``sub``; ``from pkg import
            # name`` on ``pkg`` itself
            names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in MODULES
                     else node.module for a in node.names]
        else:
            continue
        for n in names:
            target = _resolve(n)
            if target is not None and target != module:
                found.add(target)
    return found


def graph() -> dict[str, set[str]]:
    # the top-level package is a lazy namespace over the layers: it is not a layer itself
    return {m: imports(m) - {"flockenv"} for m in MODULES if m != "flockenv"}


def test_every_module_is_in_a_layer():
    for m in MODULES:
        if m != "flockenv":
            layer(m)


def test_no_import_runs_back_up():
    up = [(m, t) for m, targets in graph().items() for t in targets if layer(t) > layer(m)]
    assert not up, "imports that run back up a layer: " + ", ".join(f"{m} -> {t}" for m, t in up)


def find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``g`` (a list of nodes, the first repeated at the end), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for t in sorted(g.get(n, ())):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state:
                found = visit(t)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(g):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def test_no_import_cycle():
    cycle = find_cycle(graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_checks_see_a_cycle_and_an_upward_import():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
    assert layer("flockenv.sim.core") < layer("flockenv.engine") < layer("flockenv.app.cli")
    assert "flockenv.sim.core" in imports("flockenv.engine")


#: Modules that need an optional extra (``train``, ``rllib``): they may fail to import
#: here with a ModuleNotFoundError of a package outside flockenv, and nothing else.
OPTIONAL = ("flockenv.vector", "flockenv.training.callbacks", "flockenv.training.sb3",
            "flockenv.training.rllib")


def test_every_module_imports_alone():
    def alone(m):
        r = subprocess.run([sys.executable, "-c", f"import {m}"], capture_output=True, text=True,
                           cwd=ROOT)
        last = r.stderr.strip().splitlines()[-1] if r.returncode else ""
        extra_missing = (m in OPTIONAL and last.startswith("ModuleNotFoundError")
                         and "'flockenv" not in last)
        return m, r.returncode and not extra_missing, last

    with ThreadPoolExecutor(4) as pool:
        failed = [(m, err) for m, bad, err in pool.map(alone, sorted(MODULES)) if bad]
    assert not failed, f"modules that fail to import on their own: {failed}"


@pytest.mark.parametrize("module", ["flockenv", "flockenv.app.cli"])
def test_the_namespace_and_the_command_line_load_no_simulator(module):
    code = (f"import sys, {module}; "
            "heavy = [m for m in ('numba', 'gymnasium', 'pettingzoo', 'torch', 'matplotlib') "
            "if m in sys.modules]; print(heavy)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def test_every_package_is_installed():
    """The wheel lists its packages by hand (two of them live in folders of their own):
    every package folder must be in the list."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])
    packages = {m for m, path in MODULES.items() if path.name == "__init__.py"}
    assert packages <= listed, f"add to [tool.setuptools] packages: {sorted(packages - listed)}"


#: Most parameters a function of the package takes (``self`` and ``cls`` not counted):
#: beyond it, a call is a long positional list where a swapped pair is a wrong result.
MAX_PARAMETERS = 10


def _long_signatures(source: str, name: str) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            a = node.args
            n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)
            n -= bool(a.args) and a.args[0].arg in ("self", "cls")
            if n > MAX_PARAMETERS:
                out.append(f"{name}.{node.name} ({n})")
    return out


def test_no_function_takes_more_than_ten_parameters():
    long = [s for name, path in MODULES.items() for s in _long_signatures(path.read_text(), name)]
    assert not long, f"functions with more than {MAX_PARAMETERS} parameters: {long}"
    # the check counts what it should: eleven parameters, of which one is self
    assert _long_signatures("def f(a, b, c, d, e, f, g, h, i, j, k): pass", "m") == ["m.f (11)"]
    assert not _long_signatures("class C:\n def f(self, a, b, c, d, e, f, g, h, i, j): pass", "m")


def _compiled_loops(tree) -> list:
    """The functions of a module that Python calls compiled: decorated ``@jit`` or
    ``@across_cores``, not inlined into other compiled code."""
    out = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.FunctionDef):
            continue
        for d in node.decorator_list:
            name = d.func if isinstance(d, ast.Call) else d
            inline = isinstance(d, ast.Call) and any(k.arg == "inline" for k in d.keywords)
            if isinstance(name, ast.Name) and name.id in ("jit", "across_cores") and not inline:
                out.append(node)
    return out


def _unnamed_groups(source: str, name: str) -> list[str]:
    """Compiled loops that take a group of arguments as an anonymous tuple (a parameter
    unpacked by position, ``a, b = param``) instead of a record read by name."""
    out = []
    for f in _compiled_loops(ast.parse(source)):
        params = {a.arg for a in f.args.args}
        for node in ast.walk(f):
            if (isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Tuple)
                    and isinstance(node.value, ast.Name) and node.value.id in params):
                out.append(f"{name}.{f.name} ({node.value.id}, line {node.lineno})")
    return out


def test_compiled_loops_take_named_records():
    """Every compiled loop that Python calls reads a group of arguments through a record
    (:func:`flockenv.jit.record`: ``agents = Agents(*agents)``), never by position, so a
    swapped pair in a call is caught by name."""
    unnamed = [s for name, path in MODULES.items()
               for s in _unnamed_groups(path.read_text(), name)]
    assert not unnamed, f"groups unpacked by position, not through a record: {unnamed}"
    # the check sees what it should: a loop that unpacks a group, inlined helpers excepted
    assert _unnamed_groups("@jit\ndef f(g):\n    a, b = g\n", "m") == ["m.f (g, line 3)"]
    assert _unnamed_groups("@across_cores\ndef f(g):\n    a, b = G(*g)\n", "m") == []
    assert _unnamed_groups('@jit(inline="always")\ndef f(g):\n    a, b = g\n', "m") == []
