"""The public API: make trial runners, evaluate any saved policy, load any saved policy.

Public: ``trial_runner``, ``evaluate``, ``load_controller`` and ``HELD_OUT_SEED`` (the seed of
the held-out placements). These are stable; the rest of ``lfe_tools`` is the wiring behind them
and may change.

```python
from lfe_vision import StateSpaceBuilder
from lfe_tools.api import evaluate, trial_runner

state_map = StateSpaceBuilder().fit(trial_runner()).state_map_
state_map.save("out/map.json")
print(evaluate("out/map.json", episodes=100)["success_rate"])              # exact features
print(evaluate("out/map.json", episodes=20, vision=True)["success_rate"])  # rendered frames
```
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lfe_tools.rollouts.protocol import HELD_OUT_SEED
from lfe_tools.rollouts.runners import FastTrialRunner, RenderedTrialRunner

__all__ = ["HELD_OUT_SEED", "evaluate", "load_controller", "trial_runner"]


def trial_runner(
    *,
    vision: bool = False,
    config: Any = None,
    perception: Any = None,
    threads: int | None = None,
) -> FastTrialRunner:
    """A trial runner for ``StateSpaceBuilder.fit``: the simulator's exact features, or frames.

    ``vision=False``: batched trials on exact features (what full-scale builds use).
    ``vision=True``: every period rendered and measured by ``perception`` (a ``Perception``;
    default ``Perception()``), about 5 ms per world and period: for small builds.
    ``config``: the scene (``sim_render.SceneConfig``; default the built-in one).
    """
    if vision:
        return RenderedTrialRunner(config, perception=perception, threads=threads)
    if perception is not None:
        from lfe_vision.errors import ConfigError

        raise ConfigError("perception is used only with vision=True")
    return FastTrialRunner(config, threads=threads)


def _policy_dict(policy: str | Path | dict | Any) -> dict:
    """A saved policy of any format as its dict: a path, a dict, or an object with ``to_dict``."""
    from lfe_vision.policies import load_policy

    if isinstance(policy, (str, Path)):
        return load_policy(policy)
    if isinstance(policy, dict):
        return policy
    if hasattr(policy, "to_dict"):
        return policy.to_dict()
    from lfe_vision.errors import ConfigError

    raise ConfigError(
        f"policy must be a path, a policy dict or a StateMap, got {type(policy).__name__}"
    )


def evaluate(
    policy: str | Path | dict | Any,
    *,
    placements: str = "visible",
    episodes: int = 100,
    seed: int = HELD_OUT_SEED,
    vision: bool = False,
    appearance: str = "studio",
    perception: Any = None,
    workers: int | None = None,
) -> dict:
    """Closed-loop success of a saved policy of any format from seeded placements.

    ``policy``: a policy file's path (state map, Q table, peer network, kd leaves), its dict,
    or a ``StateMap``. ``placements``: the placement kind (``visible``, ``turned``, ``orbit``,
    ``anywhere``). ``vision=False`` drives on the simulator's exact features (batched, fast);
    ``vision=True`` renders every frame with ``appearance`` and measures it with the
    perception pipeline (``perception``: a ``PerceptionConfig``; default the built-in one),
    in ``workers`` processes. The placements and episode seeds depend only on ``seed``, so
    two policies evaluated with the same arguments meet the same episodes.

    Returns the summary: ``success_rate``, ``ci95``, ``episodes``, ``successes``,
    ``mean_steps``, ``failure_causes`` and the shares of periods by what chose the action.
    """
    from lfe_vision.errors import ConfigError
    from lfe_vision.policies import rule_from_dict
    from sim_render import PlacementSampler, SceneConfig

    if episodes < 1:
        raise ConfigError(f"episodes must be at least 1, got {episodes}")
    d = _policy_dict(policy)
    cfg = SceneConfig()
    places = PlacementSampler(cfg, placements).sample(episodes, seed=seed)
    if not vision:
        if appearance != "studio" or perception is not None:
            raise ConfigError("appearance and perception are used only with vision=True")
        from lfe_tools.rollouts.policy_eval import run_policy_fast

        summary = run_policy_fast(rule_from_dict(d), places, config=cfg, seed=seed)
        summary = {k: v for k, v in summary.items() if k not in ("outcome", "steps")}
    else:
        from lfe_tools.rollouts.episodes import EpisodeSpec, run_episodes
        from sim_render.presets import preset

        pcfg = None if perception is None else perception.to_dict()
        spec = EpisodeSpec(cfg, d, pcfg, appearance=preset(appearance).name)
        summary = run_episodes(spec, places, seed=seed, workers=workers)
    summary.update({"format": d["format"], "placements": placements, "vision": vision})
    return summary


def load_controller(path: str | Path, perception: Any = None) -> Any:
    """Load a saved policy of any format as a frame controller: ``act(frame) -> (action, info)``.

    The file is checked whole first (errors name it). ``perception``: the ``Perception``
    turning frames into features (default ``Perception()``). Call ``reset()`` at each episode
    start.
    """
    from lfe_vision.perception import Perception
    from lfe_vision.policies import controller_from_dict, load_policy

    return controller_from_dict(load_policy(path), perception or Perception())
