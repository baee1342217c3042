"""Every numeric ``lfe`` option is checked by its parser: a bad value is a one-line error, exit 2.

Nothing runs: each subcommand's work function is replaced by one that fails the test, and the
error must name the option and the value, with no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import re
from dataclasses import dataclass

import pytest

from lfe_tools.cli import arguments
from lfe_tools.cli import lfe as cli

#: (argv, option named in the error). At least one per subcommand; the bad cases once
#: found (``--base-episodes 0``, ``--max-steps 0``, ``--seed -1``, ``replay --episodes 0``,
#: ``qlearn --eval-episodes 0``, ``--workers 0``, ``--threads 0``, ``--repeats 0``) included.
BAD = [
    (["demo", "--episodes", "0"], "--episodes"),
    (["demo", "--seed", "-1"], "--seed"),
    (["demo", "--starts", "0"], "--starts"),
    (["demo", "--levels", "0"], "--levels"),
    (["demo", "--record", "-1"], "--record"),
    (["build-states", "--out", "m.json", "--seed", "-1"], "--seed"),
    (["build-states", "--out", "m.json", "--starts", "0"], "--starts"),
    (["build-states", "--out", "m.json", "--max-levels", "0"], "--max-levels"),
    (["build-states", "--out", "m.json", "--precision", "1.5"], "--precision"),
    (["build-states", "--out", "m.json", "--partial-precision", "0"], "--partial-precision"),
    (["build-states", "--out", "m.json", "--coverage-target", "nan"], "--coverage-target"),
    (["build-states", "--out", "m.json", "--coverage-samples", "0"], "--coverage-samples"),
    (["build-states", "--out", "m.json", "--max-split", "x"], "--max-split"),
    (["build-states", "--out", "m.json", "--pilot", "0"], "--pilot"),
    (["replay", "--state-map", "m.json", "--episodes", "0"], "--episodes"),
    (["replay", "--state-map", "m.json", "--seed", "-1"], "--seed"),
    (["replay", "--state-map", "m.json", "--workers", "0"], "--workers"),
    (["replay", "--state-map", "m.json", "--record", "-1"], "--record"),
    (["qlearn", "--out", "q.json", "--eval-episodes", "0"], "--eval-episodes"),
    (["qlearn", "--out", "q.json", "--test-episodes", "0"], "--test-episodes"),
    (["qlearn", "--out", "q.json", "--steps", "0"], "--steps"),
    (["qlearn", "--out", "q.json", "--seed", "-1"], "--seed"),
    (["qlearn", "--out", "q.json", "--threads", "0"], "--threads"),
    (["qlearn", "--out", "q.json", "--learning-rate", "0"], "--learning-rate"),
    (["qlearn", "--out", "q.json", "--discount", "1.5"], "--discount"),
    (["qlearn", "--out", "q.json", "--epsilon", "-0.1"], "--epsilon"),
    (["qlearn", "--out", "q.json", "--persist", "0"], "--persist"),
    (["qlearn", "--out", "q.json", "--batch", "0"], "--batch"),
    (["qlearn", "--out", "q.json", "--eval-interval", "0"], "--eval-interval"),
    (["peers", "ppo", "--out", "p", "--steps", "0"], "--steps"),
    (["peers", "ppo", "--out", "p", "--seed", "-1"], "--seed"),
    (["peers", "ppo", "--out", "p", "--envs", "0"], "--envs"),
    (["peers", "ppo", "--out", "p", "--action-repeat", "0"], "--action-repeat"),
    (["peers", "ppo", "--out", "p", "--eval-interval", "0"], "--eval-interval"),
    (["peers", "ppo", "--out", "p", "--eval-episodes", "0"], "--eval-episodes"),
    (["peers", "ppo", "--out", "p", "--test-episodes", "-1"], "--test-episodes"),
    (["peers", "ppo", "--out", "p", "--threads", "0"], "--threads"),
    (["tune-peers", "ppo", "--out", "t", "--steps", "0"], "--steps"),
    (["tune-peers", "ppo", "--out", "t", "--seed", "-1"], "--seed"),
    (["tune-peers", "ppo", "--out", "t", "--eval-interval", "0"], "--eval-interval"),
    (["tune-peers", "ppo", "--out", "t", "--eval-episodes", "0"], "--eval-episodes"),
    (["robustness", "--state-map", "m.json", "--base-episodes", "0"], "--base-episodes"),
    (["robustness", "--state-map", "m.json", "--max-steps", "0"], "--max-steps"),
    (["robustness", "--state-map", "m.json", "--episodes", "0"], "--episodes"),
    (["robustness", "--state-map", "m.json", "--seed", "-1"], "--seed"),
    (["robustness", "--state-map", "m.json", "--workers", "0"], "--workers"),
    (["reproduce", "--workers", "0"], "--workers"),
    (["bench", "sim", "--repeats", "0"], "--repeats"),
    (["dataset", "make", "r.toml", "--out", "d", "--workers", "0"], "--workers"),
    (["dataset", "view", "d", "--rrd", "x.rrd", "--episodes", "0,-1"], "--episodes"),
    (["tune", "--out", "p.json", "--seed", "-1"], "--seed"),
    (["tune", "--out", "p.json", "--frames", "0"], "--frames"),
    (["study", "memory", "--out", "s", "--seeds", "0,-1"], "--seeds"),
    (["study", "memory", "--out", "s", "--episodes", "0"], "--episodes"),
    (["study", "keep-states", "--out", "s", "--variants", "nope"], "--variants"),
]


def test_every_subcommand_has_a_bad_case() -> None:
    assert {argv[0] for argv, _ in BAD} == set(cli.SUBCOMMANDS)


@pytest.fixture
def nothing_runs(monkeypatch):
    """Every subcommand's ``func`` fails the test if called."""
    build = cli.build_parser

    def guarded(command: str | None = None) -> argparse.ArgumentParser:
        parser = build(command)
        stack = [parser]
        while stack:
            p = stack.pop()
            if p.get_default("func") is not None:
                p.set_defaults(func=lambda args: pytest.fail(f"ran {args}"))
            for action in p._actions:
                if isinstance(action, argparse._SubParsersAction):
                    stack.extend(action.choices.values())
        return parser

    monkeypatch.setattr(cli, "build_parser", guarded)


@pytest.mark.parametrize(("argv", "option"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_numeric_argument_is_a_one_line_error(argv, option, nothing_runs, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert len(errors) == 1, err
    value = argv[argv.index(option) + 1]
    assert re.search(rf"lfe {argv[0]}.*: error: argument {option}: .*{re.escape(value)}", errors[0])


@pytest.mark.parametrize(
    ("func", "text", "value"),
    [
        (arguments.positive_int, "1", 1),
        (arguments.nonnegative_int, "0", 0),
        (arguments.positive_float, "0.5", 0.5),
        (arguments.probability, "0", 0.0),
        (arguments.probability, "1", 1.0),
        (arguments.positive_probability, "1", 1.0),
        (arguments.index_list, "0,3", [0, 3]),
    ],
)
def test_good_values_pass(func, text, value) -> None:
    assert func(text) == value


@pytest.mark.parametrize(
    ("func", "text"),
    [
        (arguments.positive_int, "0"),
        (arguments.positive_int, "1.5"),
        (arguments.nonnegative_int, "-1"),
        (arguments.positive_float, "0"),
        (arguments.positive_float, "inf"),
        (arguments.probability, "1.01"),
        (arguments.probability, "nan"),
        (arguments.positive_probability, "0"),
        (arguments.index_list, ""),
        (arguments.index_list, "a"),
    ],
)
def test_bad_values_raise_argument_type_error_naming_the_value(func, text) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=re.escape(repr(text))):
        func(text)


def test_zero_is_not_replaced_by_a_default_in_the_harness(tmp_path) -> None:
    """``--base-episodes 0`` used to run 200 episodes and ``--max-steps 0`` 120 steps."""
    from lfe_tools.experiments.robustness import robustness
    from lfe_vision.errors import ConfigError

    for kw, name in (({"base_episodes": 0}, "base_episodes"), ({"max_steps": 0}, "max_steps")):
        with pytest.raises(ConfigError, match=name):
            robustness(tmp_path / "missing.json", out=tmp_path / "rob", quick=True, **kw)
    assert (
        not (tmp_path / "rob" / "cells").exists()
        and not (tmp_path / "rob/robustness.json").exists()
    )


def test_qlearn_checks_its_episode_counts_before_training(tmp_path) -> None:
    from lfe_tools.training.qlearn import run_qlearn
    from lfe_vision.errors import ConfigError

    with pytest.raises(ConfigError, match="eval_episodes must be >= 1"):
        run_qlearn(tmp_path / "q.json", steps=10, eval_episodes=0)
    assert not (tmp_path / "q.json").exists()


# -- defaults: one place per default ------------------------------------------------------------

#: Each subcommand's harness function (the one its ``main`` calls) and the options whose
#: ``dest`` is another of its parameters' names. ``dataset`` has several functions (not here).
HARNESS = {
    "demo": ("lfe_tools.experiments.demo", "run_demo", {}),
    "build-states": ("lfe_tools.training.build", "build", {}),
    "replay": ("lfe_tools.rollouts.replay", "replay", {"policy": "policy_config"}),
    "qlearn": ("lfe_tools.training.qlearn", "run_qlearn", {}),
    "peers": ("lfe_tools.training.peer_run", "run_peer", {}),
    "tune-peers": ("lfe_tools.training.peer_tuning", "tune_peer", {}),
    "robustness": ("lfe_tools.experiments.robustness", "robustness", {}),
    "reproduce": ("lfe_tools.experiments.reproduce", "reproduce", {}),
    "bench": ("lfe_tools.benchmarks.benchmarks", "run_benchmark", {}),
    "tune": ("lfe_tools.experiments.tune", "tune", {}),
    "study": ("lfe_tools.experiments.memory_study", "memory_study", {}),
}
#: Options whose default only the command has (the harness function requires the value).
CLI_ONLY = {("demo", "out"), ("reproduce", "out")}


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


def test_every_subcommand_but_dataset_has_its_harness_function() -> None:
    assert set(HARNESS) == set(cli.SUBCOMMANDS) - {"dataset"}


@pytest.mark.parametrize("command", sorted(HARNESS))
def test_option_defaults_are_the_harness_defaults(command) -> None:
    """A default re-typed in a command (and drifted from the harness's) fails here."""
    from lfe_tools.running.execution import make_backend

    module, name, renamed = HARNESS[command]
    params = inspect.signature(getattr(importlib.import_module(module), name)).parameters
    compared = 0
    for action in _subparsers()[command]._actions:
        if action.dest == "help" or (command, action.dest) in CLI_ONLY:
            continue
        param = params.get(renamed.get(action.dest, action.dest))
        if action.dest == "backend" and (param is None or param.default is None):
            want = arguments.default_of(make_backend, "name")  # main: make_backend(args.backend)
        elif param is not None and param.kind is not param.VAR_KEYWORD:
            want = None if param.default is param.empty else param.default
        else:  # not the function's: only "absent" may be the default (None, a flag's False)
            want = False if isinstance(action, argparse._StoreTrueAction) else None
        assert action.default == want, f"lfe {command} --{action.dest}: {action.default!r}"
        compared += want is not None and want is not False
    assert compared > 0 or command == "build-states"


def test_default_of_reads_through_decorators_and_dataclasses() -> None:
    from lfe_tools.training.qlearn import qlearn

    @dataclass(frozen=True)
    class Config:
        steps: int = 7

    assert hasattr(qlearn, "__wrapped__")  # locks_outputs
    assert arguments.default_of(qlearn, "test_episodes") == 300
    assert arguments.default_of(Config, "steps") == 7
    with pytest.raises(TypeError, match="no parameter 'stpes'"):
        arguments.default_of(Config, "stpes")
    with pytest.raises(TypeError, match="no default for 'out'"):
        arguments.default_of(qlearn, "out")


def test_the_held_out_count_has_one_home() -> None:
    """The defaults are the protocol's constants themselves (``is``: a re-typed 300 is another
    object), so changing the protocol changes every command."""
    from lfe_tools.experiments import table1_scales
    from lfe_tools.rollouts import protocol
    from lfe_tools.training import peer_run, qlearn

    for func in (qlearn.qlearn, qlearn.run_qlearn, peer_run.run_peer):
        assert arguments.default_of(func, "test_episodes") is protocol.HELD_OUT_EPISODES
    for func in (qlearn.qlearn, qlearn.run_qlearn):
        assert arguments.default_of(func, "eval_episodes") is protocol.VALIDATION_EPISODES
    full = table1_scales.SCALES["full"]
    assert full.episodes == full.episodes_anywhere == protocol.HELD_OUT_EPISODES


@pytest.mark.peers  # peer_training imports Stable-Baselines3 (the [peers] extra)
def test_the_peers_held_out_count_is_the_protocols() -> None:
    from lfe_tools.rollouts import protocol
    from lfe_tools.training import peer_training

    train = peer_training.train_peer
    assert arguments.default_of(train, "test_episodes") is protocol.HELD_OUT_EPISODES
