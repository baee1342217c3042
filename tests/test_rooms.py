"""The architecture on the import graph: four rooms, each importing only what it may, no cycles.

- the simulator core (``sim_render`` outside ``harness/``) imports from ``lfe_vision`` only the
  shared vocabulary: features, actions, errors, memory (the observation's memory columns);
- the library (``lfe_vision``) never imports ``sim_render`` or the CLI;
- the harness (``sim_render/harness/``) wires both;
- the CLI (``tools/``, installed as ``lfe_vision.tools``) imports the harness and the library,
  never another subcommand module, and stays thin.

Every ``import`` statement counts, also those inside functions (a lazy import is still an edge).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VOCABULARY = {
    "lfe_vision",
    "lfe_vision.features",
    "lfe_vision.actions",
    "lfe_vision.errors",
    "lfe_vision.memory",
}
#: The longest a CLI module may be (lines): argparse and one call.
CLI_MAX_LINES = 150


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[0] == "tools":
        parts = ["lfe_vision", "tools", *parts[1:]]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    out = {}
    for top in ("lfe_vision", "sim_render", "tools"):
        for path in sorted((ROOT / top).rglob("*.py")):
            out[_module_name(path)] = path
    return out


MODULES = _modules()


def _imports(path: Path) -> set[str]:
    """Project modules ``path`` imports (``from a import b`` counts ``a.b`` when it is one)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            subs = [f"{node.module}.{a.name}" for a in node.names]
            # ``from pkg import mod`` imports the module ``pkg.mod`` (its package is only run).
            names = subs if all(n in MODULES for n in subs) else [node.module]
            names += [n for n in subs if n in MODULES]
        else:
            continue
        found.update(n for n in names if n.split(".")[0] in ("lfe_vision", "sim_render"))
    return found


def _room(name: str) -> str:
    if name.startswith("lfe_vision.tools"):
        return "cli"
    if name.startswith("sim_render.harness"):
        return "harness"
    if name.startswith("sim_render"):
        return "simulator"
    return "library"


GRAPH = {name: _imports(path) for name, path in MODULES.items()}


def test_the_rooms_are_found():
    rooms = {_room(m) for m in MODULES}
    assert rooms == {"cli", "harness", "simulator", "library"}
    assert "sim_render.harness.runners" in MODULES and "sim_render.sim" in MODULES


def test_simulator_core_imports_only_the_vocabulary_from_the_library():
    bad = {
        m: sorted(i for i in deps if i.startswith("lfe_vision") and i not in VOCABULARY)
        for m, deps in GRAPH.items()
        if _room(m) == "simulator"
    }
    assert {m: v for m, v in bad.items() if v} == {}
    harness = {
        m: sorted(i for i in deps if _room(i) == "harness")
        for m, deps in GRAPH.items()
        if _room(m) == "simulator"
    }
    # The core names harness classes only as strings (Gymnasium entry points), never imports.
    assert {m: v for m, v in harness.items() if v} == {}


def test_library_never_imports_the_simulator_or_the_cli():
    bad = {
        m: sorted(i for i in deps if _room(i) in ("simulator", "harness", "cli"))
        for m, deps in GRAPH.items()
        if _room(m) == "library"
    }
    assert {m: v for m, v in bad.items() if v} == {}


def test_cli_modules_are_thin_and_never_import_each_other():
    others = {
        m: sorted(i for i in deps if _room(i) == "cli" and i != "lfe_vision.tools")
        for m, deps in GRAPH.items()
        if _room(m) == "cli"
    }
    assert {m: v for m, v in others.items() if v} == {}
    long = {
        m: n
        for m, p in MODULES.items()
        if _room(m) == "cli" and (n := len(p.read_text().splitlines())) > CLI_MAX_LINES
    }
    assert long == {}


def test_no_import_cycles():
    """Strongly connected components of the module graph are single modules (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]
    edges = {m: {d for d in deps if d in MODULES and d != m} for m, deps in GRAPH.items()}

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            # A package importing its own submodules (``__init__`` re-exports) is no cycle.
            real = [c for c in comp if not any(o.startswith(c + ".") for o in comp)]
            if len(comp) > 1 and len(real) > 1:
                cycles.append(sorted(comp))

    sys.setrecursionlimit(10_000)
    for v in edges:
        if v not in index:
            strong(v)
    assert cycles == []


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["dataset", "verify", str(ROOT / "datasets" / "reference" / "reference_clean")],
        ["dataset", "info", str(ROOT / "datasets" / "reference" / "reference_clean")],
    ],
)
def test_commands_that_do_not_render_do_not_import_mujoco(argv):
    code = (
        "import sys\n"
        "from lfe_vision.tools.cli import main\n"
        "try:\n"
        f"    main({argv!r})\n"
        "except SystemExit:\n"
        "    pass\n"
        "print('mujoco' in sys.modules, 'MUJOCO_GL' in __import__('os').environ, flush=True)\n"
    )
    env = {k: v for k, v in __import__("os").environ.items() if k != "MUJOCO_GL"}
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().splitlines()[-1] == "False False", res.stdout[-500:]


@pytest.mark.parametrize(
    ("room", "folder"), [("simulator", "sim_render"), ("harness", "sim_render/harness")]
)
def test_the_architecture_page_names_every_module_of_a_room(room, folder):
    """A newcomer finds each module in docs/architecture.md's row of its room."""
    page = (ROOT / "docs" / "architecture.md").read_text()
    row = next(ln for ln in page.splitlines() if ln.startswith(f"| **{room}**"))
    modules = sorted(p.stem for p in (ROOT / folder).glob("*.py") if p.stem != "__init__")
    missing = [m for m in modules if f"`{m}`" not in row and not m.startswith("bench_")]
    assert missing == [], f"{room} modules missing from docs/architecture.md: {missing}"
