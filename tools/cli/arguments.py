"""Argument checks of the ``lfe`` options: one type function per kind of number.

Every numeric option of every ``lfe`` subcommand is parsed by one of the type functions below
(``type=positive_int`` ...). A bad value is argparse's one-line usage error (``lfe CMD: error:
argument --x: must be an integer >= 1, got '0'``, exit status 2) before anything runs. Options
whose default depends on something else default to None in the parser, and the harness
functions they feed use ``x if x is not None else default``, so a 0 is never silently replaced
by a default. An option's default lives in one place, the harness or library function it
feeds: the parser reads it with ``default_of(func, "param")``. How the harness's processes end
is ``lfe_tools.running.shutdown``.
"""

from __future__ import annotations

import argparse
import inspect
import math
from collections.abc import Callable
from typing import Any

_INT_WORDS = {1: "an integer >= 1", 0: "an integer >= 0"}


def default_of(func: Callable[..., Any], name: str) -> Any:
    """The default of ``func``'s parameter ``name``, for ``add_argument(default=...)``.

    Read from ``inspect.signature``, which looks through decorators that use
    ``functools.wraps`` (``locks_outputs``) and gives a dataclass's fields. A parameter that
    does not exist or has no default is a ``TypeError`` (a wrong name fails at once).
    """
    param = inspect.signature(func).parameters.get(name)
    if param is None or param.default is inspect.Parameter.empty:
        what = "no parameter" if param is None else "no default for"
        raise TypeError(f"{getattr(func, '__qualname__', func)} has {what} {name!r}")
    return param.default


def _int(text: str, lo: int) -> int:
    try:
        value = int(text)
    except (TypeError, ValueError):
        value = None
    if value is None or value < lo:
        raise argparse.ArgumentTypeError(f"must be {_INT_WORDS[lo]}, got {text!r}")
    return value


def _float(text: str, ok, what: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        value = math.nan
    if not math.isfinite(value) or not ok(value):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1: counts for which 0 makes no sense (episodes, workers, steps, ...)."""
    return _int(text, 1)


def nonnegative_int(text: str) -> int:
    """An integer >= 0: seeds, and counts for which 0 means none (episodes to record)."""
    return _int(text, 0)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    return _float(text, lambda v: v > 0, "a number > 0")


def probability(text: str) -> float:
    """A number in [0, 1]."""
    return _float(text, lambda v: 0 <= v <= 1, "a number in [0, 1]")


def positive_probability(text: str) -> float:
    """A number in (0, 1]: rates, discounts, precision and coverage targets."""
    return _float(text, lambda v: 0 < v <= 1, "a number in (0, 1]")


def index_list(text: str) -> list[int]:
    """Comma-separated indices, each an integer >= 0 (``lfe dataset view --episodes 0,2``)."""
    try:
        values = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        values = [-1]
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers >= 0, got {text!r}")
    return values


def add_learning_run(p: argparse.ArgumentParser, harness: Callable[..., Any]) -> None:
    """Add a learner's budget and learning-curve options, with ``harness``'s defaults.

    ``--steps``, ``--seed``, ``--eval-interval``, ``--eval-episodes`` (``lfe peers``,
    ``lfe tune-peers``).
    """
    p.add_argument(
        "--steps",
        type=positive_int,
        default=default_of(harness, "steps"),
        help="training steps (periods)",
    )
    p.add_argument("--seed", type=nonnegative_int, default=default_of(harness, "seed"))
    p.add_argument("--eval-interval", type=positive_int, help="default: steps / 12")
    p.add_argument(
        "--eval-episodes",
        type=positive_int,
        default=default_of(harness, "eval_episodes"),
        help="validation placements",
    )
