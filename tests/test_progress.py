"""The one progress convention: lines with an ETA from the pace so far, on a clock we give."""

import pytest

from lfe_vision.progress import Steps, cli_progress, eta_text


class Clock:
    """A clock that moves only when told (no test here times the machine)."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_each_step_is_one_line_with_the_eta_of_the_pace_so_far():
    clock, lines = Clock(), []
    steps = Steps(lines.append, 4, label="episodes", unit="episodes", clock=clock)
    clock.now += 10.0
    steps.advance(note="10 frames")
    assert lines == ["episodes: 1/4 episodes, 10 frames, ETA 30 s"]  # 3 left at 10 s each
    clock.now += 30.0
    steps.advance(2)
    assert lines[-1] == "episodes: 3/4 episodes, ETA 13 s"  # 40 s for 3: 13.3 s for the last
    clock.now += 5.0
    steps.advance()
    assert lines[-1] == "episodes: 4/4 episodes, ETA 0 s" and len(lines) == 3


def test_a_resumed_run_times_only_its_own_steps():
    clock, lines = Clock(), []
    steps = Steps(lines.append, 10, label="make", unit="episodes", done=6, clock=clock)
    clock.now += 8.0
    steps.advance()
    assert lines == ["make: 7/10 episodes, ETA 24 s"]  # 8 s for 1 step, 3 left


def test_every_keeps_fast_work_short_but_always_says_the_last_step():
    clock, lines = Clock(), []
    steps = Steps(lines.append, 5, label="make", unit="episodes", every=2.0, clock=clock)
    for _ in range(5):
        clock.now += 0.5
        steps.advance()
    # at 0.5 s the first line; 1.0, 1.5 and 2.0 s are within 2 s of it (quiet); 2.5 s is the
    # last step, always said
    assert [ln.split(",")[0] for ln in lines] == ["make: 1/5 episodes", "make: 5/5 episodes"]


def test_quiet_is_none_and_says_nothing():
    steps = Steps(None, 2, label="x", clock=Clock())
    steps.advance(2)
    assert steps.done == 2
    assert cli_progress(quiet=True) is None


def test_the_cli_prints_each_line_on_stderr(capsys):
    cli_progress()("level 1: done")
    out, err = capsys.readouterr()
    assert out == "" and err == "level 1: done\n"


@pytest.mark.parametrize(
    ("seconds", "text"),
    [(0.4, "0 s"), (12.6, "13 s"), (119.4, "119 s"), (185, "3 min 05 s"), (float("nan"), "?")],
)
def test_eta_text(seconds, text):
    assert eta_text(seconds) == text
