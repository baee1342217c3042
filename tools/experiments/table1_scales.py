"""How much work each method of Table 1 gets: the scales of ``lfe reproduce``.

``SCALES`` holds ``tiny`` (the tests), ``small`` (``make demo``) and ``full`` (the committed
Table 1, docs/results.md); the full scale takes the builder's own defaults
(``builder_defaults``) rather than re-declaring them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from lfe_tools.rollouts.protocol import HELD_OUT_EPISODES, VALIDATION_EPISODES
from lfe_vision.states.builder import builder_defaults
from sim_render.config import SceneConfig

#: The builder's own defaults (the full scale takes them, never re-declares them).
BUILDER_DEFAULTS = builder_defaults()


@dataclass(frozen=True)
class Scale:
    """How much work each method gets (see the module docstring)."""

    name: str
    starts: int  # builder start placements per level (paper, gaussian)
    split_starts: int  # the same for split mode
    max_levels: int
    min_points: int  # builder minimum points per state (and kd minimum leaf size)
    min_trials: int
    max_trial_steps: int  # builder trial step limit (its default: 150)
    q_steps: int  # Q-learning search steps (per grid setting)
    q_grid: bool
    q_batch: int
    q_eval_episodes: int  # validation placements of the Q-learning curve
    q_evals: int  # evaluations over the run (the learning curve's points)
    episodes: int  # rendered held-out episodes per method from visible placements
    episodes_anywhere: int  # ... and from anywhere placements
    fast_episodes: int  # exact-feature episodes (visible and anywhere) per method, 0 = skip
    episode_limit: int | None = None  # step limit of evaluation episodes (None: the scene's)
    workers: int | None = None  # rendering processes (None: all cores)
    lean_starts: int = 30  # start placements per level of the ``lean`` row
    coverage_samples: int = 200  # feasible starts of the builder's coverage checks
    figure_grid: int = 36  # Figure 5 grid points per axis
    peer_steps: int = 1_500_000  # training steps of each peer (PPO, DQN)
    peer_eval_episodes: int = VALIDATION_EPISODES  # the peers' validation placements (Q-learning's)


SCALES = {
    "tiny": Scale(
        "tiny", starts=16, split_starts=16, max_levels=2, min_points=10, min_trials=2,
        max_trial_steps=150, q_steps=4_096, q_grid=False, q_batch=32, q_eval_episodes=4,
        q_evals=2, episodes=1, episodes_anywhere=1, fast_episodes=4, episode_limit=30,
        workers=1, figure_grid=12, lean_starts=12, coverage_samples=30, peer_steps=2_048,
        peer_eval_episodes=4,
    ),
    "small": Scale(
        "small", starts=40, split_starts=40, max_levels=4, min_points=20, min_trials=5,
        max_trial_steps=150, q_steps=150_000, q_grid=False, q_batch=128, q_eval_episodes=40,
        q_evals=6, episodes=10, episodes_anywhere=10, fast_episodes=100, lean_starts=20,
        coverage_samples=100, peer_steps=40_000, peer_eval_episodes=40,
    ),
    "full": Scale(
        "full", starts=BUILDER_DEFAULTS["starts_per_level"],
        split_starts=2 * BUILDER_DEFAULTS["starts_per_level"],
        max_levels=BUILDER_DEFAULTS["max_levels"], min_points=BUILDER_DEFAULTS["min_points"],
        min_trials=BUILDER_DEFAULTS["min_trials"],
        max_trial_steps=BUILDER_DEFAULTS["max_trial_steps"], q_steps=5_000_000, q_grid=True,
        q_batch=128, q_eval_episodes=VALIDATION_EPISODES, q_evals=20, episodes=HELD_OUT_EPISODES,
        episodes_anywhere=HELD_OUT_EPISODES, fast_episodes=HELD_OUT_EPISODES,
        coverage_samples=BUILDER_DEFAULTS["coverage_samples"],
    ),
}  # fmt: skip


# -- building / learning -------------------------------------------------------------------------


def scale_scene(scale: Scale) -> SceneConfig:
    """The scene of the scale's evaluation episodes (its step limit, when it sets one)."""
    cfg = SceneConfig()
    return replace(cfg, max_steps=scale.episode_limit) if scale.episode_limit else cfg
