"""The architecture on the import graph: rooms are packages, each importing only the rooms above it.

- the library (``lfe_vision``) imports no other room: it runs on a real robot unchanged;
- the simulator (``sim_render``) imports from the library only the shared vocabulary;
- ``lfe_tools``'s sub-packages (running, rollouts, training, data, experiments, benchmarks, the
  public ``api``, cli) import only the rooms before them in ``ROOMS``; the CLI's subcommand modules never import
  each other and stay thin.

Modules are found by the import system (``pkgutil``), not by path. Every ``import`` statement
counts, also those inside functions (a lazy import is still an edge).
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The rooms, each allowed to import only the rooms before it (and itself).
ROOMS = (
    "lfe_vision",
    "sim_render",
    "lfe_tools.running",
    "lfe_tools.rollouts",
    "lfe_tools.training",
    "lfe_tools.data",
    "lfe_tools.experiments",
    "lfe_tools.benchmarks",
    "lfe_tools.api",
    "lfe_tools.cli",
)
TOP = ("lfe_vision", "sim_render", "lfe_tools")
VOCABULARY = {
    "lfe_vision",
    "lfe_vision.features",
    "lfe_vision.actions",
    "lfe_vision.errors",
    "lfe_vision.memory",
    "lfe_vision.vocabulary",
}
#: The longest a CLI module may be (lines): argparse and one call.
CLI_MAX_LINES = 150
#: CLI modules every subcommand may import: the package and the shared option checks.
CLI_SHARED = {"lfe_tools.cli", "lfe_tools.cli.arguments"}


def _modules() -> dict[str, Path]:
    out = {}
    for top in TOP:
        package = importlib.import_module(top)
        out[top] = Path(package.__file__)
        for info in pkgutil.walk_packages(package.__path__, prefix=f"{top}."):
            out[info.name] = Path(importlib.util.find_spec(info.name).origin)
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
        found.update(n for n in names if n.split(".")[0] in TOP)
    return found


def _room(name: str) -> str:
    """The room of a module: the longest entry of ``ROOMS`` it is in (``lfe_tools`` alone: its own)."""
    rooms = [r for r in ROOMS if name == r or name.startswith(r + ".")]
    return max(rooms, key=len) if rooms else name


GRAPH = {name: _imports(path) for name, path in MODULES.items()}


def test_the_rooms_are_found():
    rooms = {_room(m) for m in MODULES}
    assert rooms == {*ROOMS, "lfe_tools"}
    assert "lfe_tools.rollouts.runners" in MODULES and "sim_render.sim" in MODULES
    assert not any(m.startswith("sim_render.harness") for m in MODULES)


def test_every_room_imports_only_the_rooms_above_it():
    order = {room: i for i, room in enumerate(ROOMS)}
    bad = {
        m: sorted(d for d in deps if _room(d) in order and order[_room(d)] > order[_room(m)])
        for m, deps in GRAPH.items()
        if _room(m) in order
    }
    assert {m: v for m, v in bad.items() if v} == {}


def test_the_tools_package_itself_imports_no_room():
    assert GRAPH["lfe_tools"] == set()


def test_simulator_imports_only_the_vocabulary_from_the_library():
    bad = {
        m: sorted(i for i in deps if i.startswith("lfe_vision") and i not in VOCABULARY)
        for m, deps in GRAPH.items()
        if _room(m) == "sim_render"
    }
    assert {m: v for m, v in bad.items() if v} == {}


def test_library_never_imports_another_room():
    bad = {
        m: sorted(i for i in deps if _room(i) != "lfe_vision")
        for m, deps in GRAPH.items()
        if _room(m) == "lfe_vision"
    }
    assert {m: v for m, v in bad.items() if v} == {}


def test_cli_modules_are_thin_and_never_import_each_other():
    others = {
        m: sorted(i for i in deps if _room(i) == "lfe_tools.cli" and i not in CLI_SHARED | {m})
        for m, deps in GRAPH.items()
        if _room(m) == "lfe_tools.cli"
    }
    assert {m: v for m, v in others.items() if v} == {}
    long = {
        m: n
        for m, p in MODULES.items()
        if _room(m) == "lfe_tools.cli" and (n := len(p.read_text().splitlines())) > CLI_MAX_LINES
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


REFERENCE = str(ROOT / "datasets" / "reference" / "reference_clean")


def _after_lfe(argv: list[str], expression: str) -> str:
    """``expression`` printed by a fresh interpreter after ``lfe ARGV`` (MUJOCO_GL unset)."""
    code = (
        "import os, sys\n"
        "from lfe_tools.cli.lfe import main\n"
        "try:\n"
        f"    main({argv!r})\n"
        "except SystemExit:\n"
        "    pass\n"
        f"print({expression}, flush=True)\n"
    )
    env = {k: v for k, v in __import__("os").environ.items() if k != "MUJOCO_GL"}
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT
    )
    assert res.returncode == 0, res.stderr
    return res.stdout.strip().splitlines()[-1]


@pytest.mark.parametrize(
    "argv", [["--help"], ["dataset", "verify", REFERENCE], ["dataset", "info", REFERENCE]]
)
def test_commands_that_do_not_render_do_not_import_mujoco(argv):
    seen = _after_lfe(argv, "'mujoco' in sys.modules, 'MUJOCO_GL' in os.environ")
    assert seen == "False False", seen


#: What a command that registers every subcommand imports: the builder (and scipy.stats with
#: it), Table 1, the peers' training.
OTHER_COMMANDS_MODULES = (
    "lfe_vision.states.builder",
    "lfe_tools.experiments.reproduce",
    "lfe_tools.training.peer_run",
)


@pytest.mark.parametrize("command", ["verify", "info", "replay"])
def test_a_dataset_command_imports_only_its_own_subcommand(command):
    """``lfe dataset ...`` is started hundreds of times (the soak, scripts): it registers only
    its own subcommand, so it does not pay seconds importing the others' modules."""
    loaded = _after_lfe(
        ["dataset", command, REFERENCE],
        f"[m for m in {OTHER_COMMANDS_MODULES!r} if m in sys.modules]",
    )
    assert loaded == "[]", loaded


def test_lfe_help_still_lists_every_subcommand(capsys):
    from lfe_tools.cli import lfe

    with pytest.raises(SystemExit):
        lfe.main(["--help"])
    listing = capsys.readouterr().out
    assert all(name in listing for name in lfe.SUBCOMMANDS), listing


@pytest.mark.parametrize("room", [r for r in ROOMS if r != "lfe_vision"])
def test_the_architecture_page_names_every_module_of_a_room(room):
    """A newcomer finds each module in docs/architecture.md's row of its room."""
    page = (ROOT / "docs" / "architecture.md").read_text()
    row = next(ln for ln in page.splitlines() if f"| `{room}` " in ln)
    modules = sorted(m.rsplit(".", 1)[1] for m in MODULES if _room(m) == room and m != room)
    missing = [m for m in modules if f"`{m}`" not in row and not m.startswith("bench_")]
    assert missing == [], f"{room} modules missing from docs/architecture.md: {missing}"
