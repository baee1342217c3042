"""Shared fixtures: one default scene per session (compiling and GL set-up are not free).

A run that leaves out the ``peers``, ``ray`` or ``export`` tests (``make test``: ``-m "not peers
and not ray and not export"``) also hides those extras' packages, so that it behaves here as on
a fresh machine where they are not installed: a test outside the marker that needs one fails
here too.
"""

from __future__ import annotations

import importlib.abc
import sys
from pathlib import Path

import pytest

from sim_render import SceneConfig, SoccerSim

#: Marker -> the optional packages its tests need (the ``[peers]`` and ``[ray]`` extras).
EXTRAS = {
    "peers": ("stable_baselines3", "sb3_contrib", "torch"),
    "ray": ("ray",),
    "export": ("pycocotools", "datasets", "pandas"),
}


class _HiddenExtras(importlib.abc.MetaPathFinder):
    """Makes ``import`` of the given top-level packages fail as if they were not installed."""

    def __init__(self, hidden: dict[str, str]) -> None:
        self.hidden = hidden  # package -> marker

    def find_spec(self, name, path=None, target=None):
        marker = self.hidden.get(name.partition(".")[0])
        if marker is not None:
            raise ModuleNotFoundError(
                f"No module named {name!r} (hidden: this run leaves out the {marker!r} tests)",
                name=name,
            )
        return None


def pytest_configure(config: pytest.Config) -> None:
    expr = config.getoption("markexpr") or ""
    hidden = {pkg: m for m, pkgs in EXTRAS.items() if f"not {m}" in expr for pkg in pkgs}
    if hidden and not any(p.partition(".")[0] in hidden for p in sys.modules):
        sys.meta_path.insert(0, _HiddenExtras(hidden))


@pytest.fixture(scope="session")
def sb3():
    """Stable-Baselines3 (with sb3-contrib and torch, one thread) for the peers' tests.

    Missing, it fails the test, never skips it: the peers are part of the project.
    """
    try:
        import sb3_contrib  # noqa: F401
        import stable_baselines3
        import torch
    except ImportError as exc:
        pytest.fail(f"the [peers] extra is missing ({exc}); pip install -e '.[test,peers]'")
    torch.set_num_threads(1)
    return stable_baselines3


@pytest.fixture(scope="session")
def config() -> SceneConfig:
    return SceneConfig()


@pytest.fixture(scope="session")
def sim(config: SceneConfig) -> SoccerSim:
    return SoccerSim(config)


@pytest.fixture(scope="session")
def renderer(sim: SoccerSim):
    from sim_render.render import Renderer

    r = Renderer(sim.model, sim.config)
    yield r
    r.close()


def tree_bytes(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` by its relative path: the bytes a byte-identical tree repeats."""
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def live_processes() -> dict[int, tuple[int, int]]:
    """Live (not zombie) processes from /proc: pid -> (parent pid, process group)."""
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            found[int(stat.parent.name)] = (int(fields[1]), int(fields[2]))
    return found


def group_members(pgid: int) -> set[int]:
    """Pids of the live processes of the process group ``pgid``."""
    return {pid for pid, (_, group) in live_processes().items() if group == pgid}


def group_gone(pgid: int, seconds: float = 60.0) -> bool:
    """Poll until no live process is left in the process group ``pgid`` (True), or give up.

    For subprocesses started with ``start_new_session=True`` (their pid is the group): once it
    holds, nothing of that run is left to write anything. ``seconds`` only bounds a failure.
    """
    import time

    deadline = time.monotonic() + seconds
    while group_members(pgid):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.02)
    return True


def count_stepped(runner) -> list[int]:
    """Make ``runner.sim.step`` record how many worlds each call steps; the list it fills.

    An independent recount of every world-period a trial runner's simulator stepped, for the
    builder's search-step accounting tests.
    """
    from sim_render.sim import Outcome

    stepped: list[int] = []
    step = runner.sim.step

    def counting(actions):
        stepped.append(int((runner.sim.outcome == int(Outcome.RUNNING)).sum()))
        return step(actions)

    runner.sim.step = counting
    return stepped


def run_lfe(args: list[str], capsys) -> tuple[int, str, str]:
    """``lfe ARGS`` in this process: its exit status, stdout and stderr (argparse errors too)."""
    from lfe_tools.cli.lfe import main

    try:
        code = main(args)
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


# -- a policy or checkpoint file that would run code when unpickled ----------------------------
class _Payload:
    """Unpickling this runs ``exec(code)`` (what a malicious file would do)."""

    def __init__(self, code: str) -> None:
        self.code = code

    def __reduce__(self):
        return (exec, (self.code,))


def craft_payload(model_zip: bytes, marker: Path) -> bytes:
    """The SB3 zip with a ``:serialized:`` entry in ``data`` that creates ``marker``."""
    import base64
    import io
    import json
    import pickle
    import zipfile

    payload = pickle.dumps(_Payload(f"open({str(marker)!r}, 'w').write('ran')"))
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(model_zip)) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            blob = src.read(item.filename)
            if item.filename == "data":
                data = json.loads(blob)
                data["payload"] = {
                    ":type:": "<class 'object'>",
                    ":serialized:": base64.b64encode(payload).decode(),
                }
                blob = json.dumps(data).encode()
            dst.writestr(item, blob)
    return out.getvalue()
