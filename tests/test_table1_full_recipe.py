"""``make table1-full``: the full Table 1's commands make what ``lfe reproduce --full`` reuses.

The recipe is too long to run here (about 15 hours), so its commands are read from ``make -n``
and checked against what the run reads: a Q table per learner seed beside ``out/q.json``, and
in ``out/peers_full/`` one trained peer per peer row (with the row's learner and observation) and
the strongest peer's further seeds, each at Q-learning's budget.
"""

import re
import shlex
import subprocess
from pathlib import Path

import pytest

from lfe_tools.experiments.table1_policies import PEER_ROWS
from lfe_tools.experiments.table1_seeds import SEEDS, seed_name

ROOT = Path(__file__).resolve().parents[1]
#: Q-learning's budget, which every learner of the full run gets (docs/results.md).
BUDGET = {"--steps": "1500000", "--eval-interval": "125000"}


@pytest.fixture(scope="module")
def commands() -> list[list[str]]:
    """The recipe's ``lfe`` commands, as ``make -n -B`` prints them (nothing runs)."""
    res = subprocess.run(
        ["make", "-n", "-B", "-C", str(ROOT), "table1-full"],
        capture_output=True,
        text=True,
        check=True,
    )
    text = re.sub(r"\\\n\s*", " ", res.stdout)  # join continued lines
    text = re.sub(r"\$\(test -d \S+ && echo --resume\)", "", text)
    return [shlex.split(ln)[1:] for ln in text.splitlines() if re.match(r"\S*/lfe ", ln)]


def _option(cmd: list[str], name: str, default: str | None = None) -> str | None:
    return cmd[cmd.index(name) + 1] if name in cmd else default


def _at_budget(cmd: list[str]) -> bool:
    return all(_option(cmd, k) == v for k, v in BUDGET.items())


def test_q_learning_runs_for_every_seed_beside_the_q_table(commands):
    q = [c for c in commands if c[0] == "qlearn"]
    outs = {_option(c, "--out"): _option(c, "--seed", "0") for c in q}
    assert outs == {
        ("out/q.json" if s == 0 else f"out/q_seed{s}.json"): str(s) for s in SEEDS
    }
    assert all(_at_budget(c) for c in q)


def test_every_peer_row_is_trained_with_its_learner_and_observation(commands):
    peers = {_option(c, "--out"): c for c in commands if c[0] == "peers"}
    for key, row in PEER_ROWS.items():
        cmd = peers[f"out/peers_full/{key}"]
        assert cmd[1] == row["learner"].replace("_", "-")
        assert _option(cmd, "--observation", "features") == row.get("observation", "features")
        assert _option(cmd, "--settings", "default") == row.get("settings", "default")
        assert _option(cmd, "--seed", "0") == "0"
        assert _at_budget(cmd)
    # The strongest peer of the last full run, over the other seeds (its row's settings).
    for seed in SEEDS[1:]:
        cmd = peers[f"out/peers_full/{seed_name('recurrent_ppo', seed)}"]
        assert cmd[1] == "recurrent-ppo" and _option(cmd, "--seed") == str(seed)
        assert _option(cmd, "--observation", "features") == "features" and _at_budget(cmd)


def test_the_reproduce_run_reads_what_the_recipe_made(commands):
    (run,) = [c for c in commands if c[0] == "reproduce"]
    assert "--full" in run
    assert _option(run, "--q-table") == "out/q.json"
    assert _option(run, "--peers-from") == "out/peers_full"
