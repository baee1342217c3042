"""Training the Stable-Baselines3 peers (PPO, DQN, RecurrentPPO) on the task, with a learning curve.

The harness of ``lfe peers``: it wires the simulator's environments
(``lfe_tools.training.peer_envs``) and the library's saved network policy
(``lfe_vision.baselines.peers``) with the Q-learning baseline's protocol, so that the peers'
rows of Table 1 are measured as that baseline's are:

- **Learning curve**: every ``eval_interval`` training steps, greedy (deterministic) success on
  fixed validation placements (``visible``, ``protocol.VALIDATION_SEED``, as Q-learning's), run by
  ``lfe_tools.rollouts.policy_eval.run_policy_fast`` on exact features, the loop Q-learning's
  ``QEvaluator`` runs (pixel policies: rendered episodes from the same placements). A point is
  ``(training steps, success, validation periods so far)``.
- **Plateau and search**: ``qlearning.search_time`` with the config's window and tolerance:
  the training steps to the first point within the tolerance of the plateau plus the periods of
  the validation episodes run up to it (they decide when learning may stop).
- **When a point is taken**: at the start of the first rollout (SB3's ``on_rollout_start``)
  after the training steps reach the next multiple of ``eval_interval``; the model then has
  learned from every step collected so far. PPO collects ``n_steps x n_envs`` decisions
  (``action_repeat`` periods each) per rollout, so its points and its last step land about
  on multiples of that.
- **Budget**: ``total_steps`` control periods are ``total_steps / action_repeat`` SB3
  timesteps (decisions); training stops there (PPO: at the end of that rollout). A decision
  cut short by an episode's end counts only the periods it ran, so a run's ``steps`` can fall
  a little short of ``total_steps``; the report gives both counts.
- **Checkpoints** (``--resume``): after every point, ``OUT/checkpoint/`` holds the SB3 model
  (``model.zip``), DQN's replay buffer (``replay_buffer.pkl``) and ``state.json`` (the curve,
  counters, the start stream), replaced as a whole: the project's one checkpoint
  (``lfe_vision.checkpoint.Checkpoint``, layout ``"dir"``). A resumed run loads them and continues
  the same curve and schedule; its worlds start new episodes (SB3 does not save the
  environment), from seeds derived from the run seed and the step count.
- **Snapshots**: at every point, ``OUT/snapshots/STEPS.json`` (the network then, as a saved
  policy, with the point in its report), so that every point can be evaluated again elsewhere
  (Table 1's report set, ``lfe_tools.experiments.report_set``) without training again.
- **Result**: ``OUT/policy.json`` (format ``lfe-sb3-policy``: the model, its settings and this
  report) and ``OUT/report.json``. The checkpoint stays, so a finished run can be resumed
  with a larger ``--steps`` while its curve still rises.

torch runs on the CPU with one thread (``peers.require_sb3``); everything is seeded.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from lfe_tools.rollouts.policy_eval import run_policy_fast
from lfe_tools.rollouts.protocol import HELD_OUT_EPISODES, HELD_OUT_SEED, VALIDATION_SEED
from lfe_tools.training.peer_envs import FeatureVecEnv, derived_seed, pixel_vec_env
from lfe_vision.baselines.peer_config import PeerConfig
from lfe_vision.baselines.peers import (
    PeerPolicy,
    PeerRule,
    greedy_actions,
    learner_class,
    require_sb3,
)
from lfe_vision.baselines.qlearning import search_time
from lfe_vision.checkpoint import READ_ERRORS, Checkpoint
from lfe_vision.errors import ConfigError, LfeError, StateMapError
from lfe_vision.evaluation import summarize_episodes
from lfe_vision.jsonfile import as_json, write_json
from lfe_vision.outputs import locks_outputs
from lfe_vision.progress import Progress
from sim_render.batch import BatchSim
from sim_render.config import SceneConfig
from sim_render.placement import Placement, PlacementSampler

CHECKPOINT_FORMAT = "lfe-peer-checkpoint"
CHECKPOINT_VERSION = 2
SNAPSHOT_DIR = "snapshots"  # OUT/snapshots/STEPS.json: the network at each curve point
MODEL_FILE, BUFFER_FILE = "model.zip", "replay_buffer.npz"  # in the checkpoint folder
#: The replay buffer's arrays saved and restored (DQN), and SB3's counters kept in state.json.
BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
SB3_COUNTERS = ("num_timesteps", "_n_updates", "_episode_num", "_n_calls", "exploration_rate")



class PeerCheckpointError(StateMapError):
    """A peer checkpoint is missing parts, corrupted, or from a run with other settings."""


# -- evaluation --------------------------------------------------------------------------------
class FeatureEvaluator:
    """``evaluate(model) -> (success rate, periods)``: greedy episodes on exact features.

    ``run_policy_fast`` from fixed placements with the episode seed ``seed``, as
    ``lfe_tools.training.qlearning_env.QEvaluator`` runs the Q table. ``config``: the run's
    ``PeerConfig`` (what the network sees: observation, stack, LSTM; its ``action_repeat``);
    without it, the memoryless features with ``action_repeat``.
    """

    def __init__(
        self,
        placements: list[Placement],
        scene: SceneConfig | None = None,
        *,
        action_repeat: int = 1,
        seed: int = 0,
        threads: int | None = None,
        config: PeerConfig | None = None,
    ) -> None:
        self.placements = list(placements)
        self.scene = scene or SceneConfig()
        self.config = config or PeerConfig(action_repeat=int(action_repeat))
        self.seed = int(seed)
        self.sim = BatchSim(self.scene, threads=threads)

    def run(self, model: Any) -> dict:
        """``run_policy_fast``'s summary of the greedy network."""
        rule = PeerRule.of(model, self.config)
        return run_policy_fast(
            rule, self.placements, config=self.scene, seed=self.seed, sim=self.sim
        )

    def __call__(self, model: Any) -> tuple[float, int]:
        """Success rate of the greedy network and the control periods its episodes took."""
        out = self.run(model)
        return float(out["success_rate"]), int(np.sum(out["steps"]))

    def close(self) -> None:
        """Release the physics threads."""
        self.sim.close()


class PixelEvaluator:
    """``evaluate(model) -> (success rate, periods)``: greedy episodes on rendered frames.

    One ``ShootEnv(obs="pixels")`` episode per placement, to the scene's step limit, each
    seeded from a stream of ``seed``.
    """

    def __init__(
        self,
        placements: list[Placement],
        scene: SceneConfig | None = None,
        *,
        pixel_shape: tuple[int, int] = (84, 84),
        action_repeat: int = 1,
        seed: int = 0,
    ) -> None:
        from sim_render.gym_env import ShootEnv

        self.placements = list(placements)
        self.action_repeat = int(action_repeat)
        self.seed = int(seed)
        self.env = ShootEnv(scene, obs="pixels", pixel_shape=tuple(pixel_shape))

    def run(self, model: Any) -> dict:
        """Summary (``summarize_episodes`` plus ``steps``) of the greedy network's episodes."""
        rng = np.random.default_rng(self.seed)
        outcomes, steps = [], []
        for p in self.placements:
            obs, info = self.env.reset(seed=int(rng.integers(0, 2**31)), options={"placement": p})
            done, period, action = False, 0, 0
            while not done:
                if period % self.action_repeat == 0:
                    action = int(greedy_actions(model, obs[None])[0])
                obs, _, terminated, truncated, info = self.env.step(action)
                done = terminated or truncated
                period += 1
            outcomes.append(info["outcome"])
            steps.append(info["steps"])
        out = summarize_episodes(outcomes, steps)
        out["steps"] = np.array(steps)
        return out

    def __call__(self, model: Any) -> tuple[float, int]:
        """Success rate of the greedy network and the control periods its episodes took."""
        out = self.run(model)
        return float(out["success_rate"]), int(np.sum(out["steps"]))

    def close(self) -> None:
        """Free the renderer."""
        self.env.close()


def validation_placements(
    scene: SceneConfig, n: int, seed: int = VALIDATION_SEED
) -> list[Placement]:
    """The learning curve's fixed ``visible`` placements (those of Q-learning for the seed)."""
    return PlacementSampler(scene, "visible").sample(n, seed=seed)


# -- the run -------------------------------------------------------------------------------------
class PeerRun:
    """One peer training run writing into ``out`` (see the module docstring).

    Args:
        config: the run's settings.
        out: the output directory (policy, report, checkpoint).
        scene: the scene (default ``SceneConfig()``).
        validation: the learning curve's placements (default ``validation_placements``).
        threads: physics threads of the feature worlds and the evaluator.
        progress: called with one line per learning-curve point.
    """

    def __init__(
        self,
        config: PeerConfig,
        out: str | Path,
        *,
        scene: SceneConfig | None = None,
        validation: list[Placement] | None = None,
        threads: int | None = None,
        progress: Progress | None = None,
    ) -> None:
        self.config = config
        self.out = Path(out)
        self.scene = scene or SceneConfig()
        self.validation = (
            list(validation)
            if validation is not None
            else validation_placements(self.scene, config.eval_episodes)
        )
        self.threads = threads
        self.progress = progress
        self.curve: list[tuple[int, float, int]] = []
        self.eval_periods = 0
        self.next_eval = config.eval_interval
        self.wall = 0.0  # seconds of this run so far (training, validation, checkpoints)
        self.train_seconds = 0.0  # seconds spent in SB3's learn, validation excluded
        self.model: Any = None
        self.env: Any = None  # what SB3 steps: the feature worlds (stacked), or pixel worlds
        self._features: FeatureVecEnv | None = None
        self._counter: Any = None
        self._t0 = 0.0
        self._lap = 0.0

    @property
    def checkpoint_dir(self) -> Path:
        """Where the checkpoint lives."""
        return self.out / "checkpoint"

    @property
    def steps(self) -> int:
        """Training steps so far: control periods of the training episodes, summed over worlds."""
        return int(self._counter.steps) if self._counter is not None else 0

    @property
    def decisions(self) -> int:
        """SB3's own count: decisions summed over worlds (``steps / action_repeat`` or more)."""
        return int(self.model.num_timesteps) if self.model is not None else 0

    # -- set-up --------------------------------------------------------------------------------
    def _make_env(self, steps: int) -> None:
        cfg = self.config
        # A resumed run's worlds start from new seeds, so they do not replay the first starts.
        seed = cfg.seed if steps == 0 else derived_seed(cfg.seed, steps)
        if cfg.observation == "pixels":
            from stable_baselines3.common.vec_env import VecTransposeImage

            venv, self._counter = pixel_vec_env(cfg, self.scene, seed=seed, steps=steps)
            self.env = VecTransposeImage(venv)
            self._features = None
        else:
            self._features = FeatureVecEnv(
                cfg, self.scene, seed=seed, steps=steps, threads=self.threads
            )
            self._counter = self._features.counter
            self.env = self._features
            if cfg.observation == "stack":
                from stable_baselines3.common.vec_env import VecFrameStack

                self.env = VecFrameStack(self._features, cfg.frame_stack)

    def _new_model(self, steps: int = 0) -> None:
        cfg = self.config
        self._make_env(steps)
        cls = learner_class(cfg.learner)
        self.model = cls(
            cfg.policy_name,
            self.env,
            seed=cfg.seed,
            device="cpu",
            verbose=0,
            **cfg.learner_kwargs(),
        )

    def _evaluator(self) -> Any:
        cfg = self.config
        if cfg.observation == "pixels":
            return PixelEvaluator(
                self.validation,
                self.scene,
                pixel_shape=cfg.pixel_shape,
                action_repeat=cfg.action_repeat,
            )
        return FeatureEvaluator(self.validation, self.scene, threads=self.threads, config=cfg)

    # -- the learning curve ----------------------------------------------------------------------
    def validate(self, evaluate: Callable[[Any], tuple[float, int]]) -> None:
        """Take a learning-curve point now, log it and write the checkpoint."""
        now = time.perf_counter()
        self.train_seconds += now - self._lap
        success, periods = evaluate(self.model)
        self.eval_periods += int(periods)
        self.curve.append((self.steps, float(success), self.eval_periods))
        self.save_snapshot()
        while self.next_eval <= self.steps:
            self.next_eval += self.config.eval_interval
        self.wall = now - self._t0
        if self.progress:
            cfg = self.config
            episodes, goals = self._episodes()
            self.progress(
                f"  {self.steps:>12,} steps  success {success:6.1%}  "
                f"stage {cfg.schedule.stage_at(self.steps)}  episodes {episodes:,} "
                f"(goals {goals:,})  validation periods {self.eval_periods:,}  "
                f"{self.steps / max(self.train_seconds, 1e-9):,.0f} training steps/s"
            )
        self.save_checkpoint()
        self._lap = time.perf_counter()
        self.wall = self._lap - self._t0

    def save_snapshot(self) -> Path:
        """Write the network of the curve's last point to ``OUT/snapshots/STEPS.json``."""
        steps, success, periods = self.curve[-1]
        point = {"training_steps": steps, "success": success, "validation_periods": periods}
        path = self.out / SNAPSHOT_DIR / f"{steps:010d}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        PeerPolicy.from_model(self.model, self.config.to_dict(), report={"point": point}).save(path)
        return path

    def _episodes(self) -> tuple[int, int]:
        """Training episodes ended and goals scored so far."""
        return self._counter.episodes, self._counter.goals

    # -- checkpoints -----------------------------------------------------------------------------
    def checkpoint(self) -> Checkpoint:
        """``OUT/checkpoint/``: the project's one checkpoint, a folder replaced as a whole."""
        return Checkpoint(
            self.checkpoint_dir,
            format=CHECKPOINT_FORMAT,
            version=CHECKPOINT_VERSION,
            settings={"config": self.config.resumable_dict()},
            what="peer checkpoint",
            error=PeerCheckpointError,
            layout="dir",
            unreadable_hint="remove it or train without --resume",
            mismatch_hint="resume with the same ones (only --steps and the validation interval "
            "may change)",
        )

    def save_checkpoint(self) -> Path:
        """Write ``OUT/checkpoint/``: the SB3 model, DQN's replay buffer and the run's state."""
        files: dict[str, Callable[[Path], Any]] = {MODEL_FILE: self.model.save}
        if self.config.learner == "dqn":
            files[BUFFER_FILE] = self._save_buffer
        env = self._features
        episodes, goals = self._episodes()
        state = {
            "steps": self.steps,
            "decisions": self.decisions,
            "next_eval": self.next_eval,
            "curve": [[int(s), float(r), int(p)] for s, r, p in self.curve],
            "eval_periods": self.eval_periods,
            "wall": self.wall,
            "train_seconds": self.train_seconds,
            "episodes": episodes,
            "goals": goals,
            "start_rng": (env.rng.bit_generator.state if env is not None else None),
            "sb3": {k: getattr(self.model, k) for k in SB3_COUNTERS if hasattr(self.model, k)},
        }
        ckpt = self.checkpoint()
        ckpt.save({}, state, files=files)
        return ckpt.path

    def load_checkpoint(self) -> None:
        """Restore the model, buffer, curve and counters from ``OUT/checkpoint/``.

        Nothing is unpickled: the model is built anew from the run's config and only its
        parameters are read from ``model.zip`` (SB3's ``set_parameters``, ``torch.load`` with
        ``weights_only``); SB3's counters come from ``state.json``, DQN's replay buffer from
        plain arrays (``replay_buffer.npz``).
        """
        cfg = self.config
        ckpt = self.checkpoint()
        loaded = ckpt.load()
        if loaded is None:
            raise PeerCheckpointError(f"no peer checkpoint in {ckpt.path} to resume")
        _, state = loaded
        reading = ckpt.file(MODEL_FILE)
        try:
            steps = int(state["steps"])
            self._new_model(steps)
            self.model.set_parameters(str(reading), exact_match=True, device="cpu")
            for name, value in state["sb3"].items():
                setattr(self.model, name, type(getattr(self.model, name))(value))
            if cfg.learner == "dqn":
                reading = ckpt.file(BUFFER_FILE)
                self._load_buffer(reading)
            reading = ckpt.file("state.json")
            # SB3's load re-seeds everything with the run seed; a resumed run is seeded from the
            # run seed and its step count instead, so it does not replay the first run's draws.
            self.model.set_random_seed(derived_seed(cfg.seed, steps))
            if self.decisions != int(state["decisions"]):
                raise PeerCheckpointError(
                    f"{ckpt.folder}: the model has made {self.decisions} decisions, its state "
                    f"says {state['decisions']}"
                )
            self.curve = [(int(s), float(r), int(p)) for s, r, p in state["curve"]]
            self.eval_periods = int(state["eval_periods"])
            self.next_eval = int(state["next_eval"])
            self.wall = float(state["wall"])
            self.train_seconds = float(state["train_seconds"])
            self._counter.episodes = int(state["episodes"])
            self._counter.goals = int(state["goals"])
            if self._features is not None and state.get("start_rng"):
                self._features.rng.bit_generator.state = state["start_rng"]
        except LfeError:
            raise
        except READ_ERRORS as exc:  # a damaged model, buffer or state
            raise ckpt.unreadable(exc, reading) from None

    def _save_buffer(self, path: Path) -> None:
        """DQN's replay buffer as plain arrays (``BUFFER_ARRAYS``, position, fullness)."""
        buf = self.model.replay_buffer
        arrays = {k: getattr(buf, k) for k in BUFFER_ARRAYS if getattr(buf, k, None) is not None}
        with open(path, "wb") as f:
            np.savez(f, pos=buf.pos, full=buf.full, **arrays)

    def _load_buffer(self, path: Path) -> None:
        """Fill the new model's replay buffer from ``_save_buffer``'s arrays (no pickle)."""
        buf = self.model.replay_buffer
        with np.load(path, allow_pickle=False) as z:
            for k in BUFFER_ARRAYS:
                if k in z.files:
                    getattr(buf, k)[...] = z[k]
            buf.pos, buf.full = int(z["pos"]), bool(z["full"])

    # -- the whole run ---------------------------------------------------------------------------
    def fit(self, *, resume: bool = False) -> PeerRun:
        """Train to ``total_steps`` (from the checkpoint with ``resume``); return the run.

        What it learned is in ``model`` and its report (curve, plateau, search) in ``report_``.
        """
        from stable_baselines3.common.callbacks import BaseCallback

        require_sb3()
        cfg = self.config
        resumed = resume and self.checkpoint().exists()
        if resumed:
            self.load_checkpoint()
            if self.progress:
                self.progress(
                    f"resuming {cfg.learner} at {self.steps:,} steps ({len(self.curve)} points)"
                )
        else:
            self._new_model()
        evaluate = self._evaluator()
        run = self

        class Validation(BaseCallback):
            """Takes the learning-curve points between rollouts."""

            def _on_rollout_start(self) -> None:
                if run.steps >= run.next_eval:
                    run.validate(evaluate)

            def _on_step(self) -> bool:
                return True

        self._t0 = time.perf_counter() - self.wall
        self._lap = time.perf_counter()
        try:
            # The budget in SB3's timesteps: total_steps periods / action_repeat decisions.
            remaining = cfg.decisions(cfg.total_steps) - self.decisions
            if remaining > 0:
                self.model.learn(
                    total_timesteps=remaining,
                    callback=Validation(),
                    reset_num_timesteps=not resumed,
                )
            if not self.curve or self.curve[-1][0] < self.steps:
                self.validate(evaluate)  # the last point, at the end of training
        finally:
            evaluate.close()
        plateau, search = search_time(
            self.curve, window=cfg.plateau_window, tolerance=cfg.plateau_tolerance
        )
        episodes, goals = self._episodes()
        self.report_ = {
            "learner": cfg.learner,
            "observation": cfg.observation,
            "policy": cfg.policy_name,
            "n_states": None,  # a network: no discrete states
            "steps": self.steps,
            "decisions": self.decisions,
            "action_repeat": cfg.action_repeat,
            "episodes": episodes,
            "training_goals": goals,
            "curve": [[int(s), float(r), int(p)] for s, r, p in self.curve],
            "plateau": plateau,
            "search_steps": search,
            "validation_periods": self.eval_periods,
            "validation_episodes": len(self.validation),
            "wall_seconds": self.wall,
            "train_seconds": self.train_seconds,
            "train_steps_per_second": self.steps / self.train_seconds
            if self.train_seconds
            else None,
            "steps_per_second": self.steps / self.wall if self.wall else None,
            "resumed": bool(resumed),
        }
        return self

    def close(self) -> None:
        """Release the environments."""
        if self.env is not None:
            self.env.close()
            self.env = None


# -- held-out test and the whole command -------------------------------------------------------
def held_out(
    model: Any,
    config: PeerConfig,
    scene: SceneConfig,
    *,
    episodes: int,
    seed: int = HELD_OUT_SEED,
    threads: int | None = None,
) -> dict:
    """Greedy success from ``episodes`` held-out ``visible`` and ``anywhere`` placements.

    Exact features for feature policies (``run_policy_fast``), rendered frames for pixel ones
    (``visible`` only: rendering is slow). Vision in the loop for either: ``lfe replay``.
    """
    out: dict[str, Any] = {}
    kinds = ("visible",) if config.observation == "pixels" else ("visible", "anywhere")
    for kind in kinds:
        places = PlacementSampler(scene, kind).sample(episodes, seed=seed)
        if config.observation == "pixels":
            ev: Any = PixelEvaluator(
                places,
                scene,
                pixel_shape=config.pixel_shape,
                action_repeat=config.action_repeat,
                seed=seed,
            )
        else:
            ev = FeatureEvaluator(places, scene, seed=seed, threads=threads, config=config)
        try:
            res = ev.run(model)
        finally:
            ev.close()
        out[kind] = {
            "placements": kind,
            "seed": seed,
            "features": "none (rendered pixels)" if config.observation == "pixels" else "exact",
            **{k: res[k] for k in ("episodes", "successes", "success_rate", "ci95")},
            "mean_steps": res["mean_steps"],
            "failure_causes": res["failure_causes"],
        }
    return out


@locks_outputs(out="dir")
def train_peer(
    config: PeerConfig,
    out: str | Path,
    *,
    resume: bool = False,
    scene: SceneConfig | None = None,
    validation_seed: int = VALIDATION_SEED,
    test_episodes: int = HELD_OUT_EPISODES,
    threads: int | None = None,
    progress: Progress | None = None,
) -> dict:
    """Train one peer into ``out`` and return its report (also in ``out/report.json``).

    A single training run, not a fan-out (``docs/cluster.md``): it does not go through
    ``lfe_tools.running.execution.run_jobs``; to train several peers on several nodes, run
    several ``lfe peers`` commands there.

    Writes ``out/policy.json`` (format ``lfe-sb3-policy``), ``out/report.json`` and keeps
    ``out/checkpoint/`` for ``resume``.
    """
    require_sb3()  # a clear error before any work when the extra is missing
    if test_episodes < 0:
        raise ConfigError(f"--test-episodes must be >= 0, got {test_episodes}")
    scene = scene or SceneConfig()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out must be a directory, got the file {out}")
    if progress:
        progress(
            f"{config.learner} ({config.policy_name}, {config.observation}), "
            f"{config.total_steps:,} steps, {config.n_envs} worlds, seed {config.seed}, "
            f"validation every {config.eval_interval:,} steps on {config.eval_episodes} "
            f"placements"
        )
    run = PeerRun(
        config,
        out,
        scene=scene,
        validation=validation_placements(scene, config.eval_episodes, validation_seed),
        threads=threads,
        progress=progress,
    )
    try:
        report = run.fit(resume=resume).report_
        model = run.model
    finally:
        run.close()
    report["validation_seed"] = validation_seed
    if test_episodes > 0:
        report["held_out"] = held_out(model, config, scene, episodes=test_episodes, threads=threads)
    report["config"] = config.to_dict()
    report["path"] = str(out / "policy.json")
    report = as_json(report, strict=True)
    policy = PeerPolicy.from_model(model, config.to_dict(), report=report)
    policy.save(out / "policy.json")
    write_json(out / "report.json", report, indent=2, allow_nan=False)
    return report
