"""The simulator side of the Q-learning baseline (``lfe_vision.baselines.qlearning``).

- ``BatchQEnv``: ``QEnvironment`` on ``BatchSim``: a full batch of worlds on exact features,
  with last-seen sides, where a world whose episode ended restarts at once from a fresh seeded
  placement (``visible`` in a difficulty range, or ``anywhere``).
- ``run_q_fast``: greedy closed-loop episodes of a saved Q-table policy on exact (optionally
  noisy, optionally delayed) features, the counterpart of ``closed_loop.run_map_fast``.
- ``QEvaluator``: the learner's periodic evaluation, ``run_q_fast`` on fixed placements.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lfe_tools.rollouts.feature_noise import FeatureNoise
from lfe_tools.rollouts.policy_eval import run_policy_fast
from lfe_vision.baselines.handmade import Thresholds
from lfe_vision.baselines.qpolicy import QPolicy, QTablePolicy
from lfe_vision.features import Side, SideMemory
from sim_render.batch import BatchSim
from sim_render.config import SceneConfig
from sim_render.placement import Placement, PlacementSampler
from sim_render.sim import Outcome


def _derived_seed(*parts: int) -> int:
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1)[0])


class BatchQEnv:
    """``n`` worlds for Q-learning on exact features (``sim_render.batch.BatchSim``).

    Placements are drawn in order from pools of ``pool_size`` seeded placements per
    (kind, difficulty range), refilled from seeds derived from ``seed``, the pool key and the
    refill count; execution-noise seeds come from the environment's own stream. Observations
    are the current exact features (the config's ``sensor_delay`` is not modelled here).
    """

    def __init__(
        self,
        n: int,
        config: SceneConfig | None = None,
        *,
        seed: int = 0,
        threads: int | None = None,
        pool_size: int = 1024,
    ) -> None:
        self.n = int(n)
        self.config = config or SceneConfig()
        self.seed = int(seed)
        self.pool_size = int(pool_size)
        self.sim = BatchSim(self.config, threads=threads)
        self.sides = SideMemory(self.n)
        self.rng = np.random.default_rng(_derived_seed(self.seed, 1))
        self._samplers: dict[tuple, PlacementSampler] = {}
        self._pools: dict[tuple, list[Any]] = {}  # key -> [refills, position, placements]

    def close(self) -> None:
        """Release the thread pool."""
        self.sim.close()

    # -- placements --------------------------------------------------------------------------
    @staticmethod
    def _key(kind: str, difficulty: tuple[float, float]) -> tuple:
        return ("anywhere", 0.0, 1.0) if kind == "anywhere" else (kind, *map(float, difficulty))

    def _fill(self, key: tuple, refill: int) -> list[Placement]:
        if key not in self._samplers:
            self._samplers[key] = PlacementSampler(self.config, key[0], difficulty=key[1:])
        kind_id = 1 if key[0] == "anywhere" else 0
        seed = _derived_seed(
            self.seed, 2, kind_id, round(key[1] * 1e6), round(key[2] * 1e6), refill
        )
        return self._samplers[key].sample(self.pool_size, seed=seed)

    def _draw(self, key: tuple) -> Placement:
        pool = self._pools.get(key)
        if pool is None or pool[1] >= len(pool[2]):
            refills = 0 if pool is None else pool[0]
            pool = [refills + 1, 0, self._fill(key, refills)]
            self._pools[key] = pool
        pool[1] += 1
        return pool[2][pool[1] - 1]

    # -- protocol ----------------------------------------------------------------------------
    def reset_worlds(
        self, rows: np.ndarray, difficulty: tuple[float, float], anywhere: np.ndarray
    ) -> None:
        """New episodes in ``rows`` (``anywhere`` placements where the mask is set)."""
        rows = np.asarray(rows, dtype=np.int64)
        anywhere = np.broadcast_to(np.asarray(anywhere, dtype=bool), rows.shape)
        places = [
            self._draw(self._key("anywhere" if a else "visible", difficulty)) for a in anywhere
        ]
        seeds = self.rng.integers(0, 2**31, len(rows)).tolist()
        if self.sim.n != self.n:
            if len(rows) != self.n or not (np.sort(rows) == np.arange(self.n)).all():
                raise ValueError("the first reset_worlds call must start every world")
            order = np.argsort(rows)
            self.sim.reset([places[i] for i in order], [seeds[i] for i in order])
        else:
            self.sim.reset_worlds(rows, places, seeds)
        self.sides.ball[rows] = int(Side.UNKNOWN)
        self.sides.goal[rows] = int(Side.UNKNOWN)

    def observe(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact features of ``rows`` (default all) and their last-seen sides."""
        rows = np.arange(self.n) if rows is None else np.asarray(rows, dtype=np.int64)
        vectors = self.sim.ground_truth(rows).vectors
        self.sides.update(vectors, rows)
        return vectors, self.sides.ball[rows].copy(), self.sides.goal[rows].copy()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control period; masks (done, scored, truncated)."""
        out = self.sim.step(actions).outcome
        return (
            out != int(Outcome.RUNNING),
            out == int(Outcome.SCORED),
            out == int(Outcome.TIMEOUT),
        )

    def get_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """(arrays, meta) for a checkpoint."""
        snap = self.sim.get_state()
        arrays = {
            "sim_states": snap["states"],
            "sim_outcome": snap["outcome"],
            "sim_steps": snap["steps"],
            "sim_noise_previous": snap["noise_previous"],
            "side_ball": self.sides.ball,
            "side_goal": self.sides.goal,
        }
        meta = {
            "seed": self.seed,
            "pool_size": self.pool_size,
            "rng": self.rng.bit_generator.state,
            "noise_rng": snap["noise_rng"],
            "pools": [[list(k), p[0], p[1]] for k, p in self._pools.items()],
        }
        return arrays, meta

    def set_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        """Restore a ``get_state`` snapshot (pools are re-sampled from their seeds)."""
        if meta["seed"] != self.seed or meta["pool_size"] != self.pool_size:
            raise ValueError(
                f"snapshot of an environment with seed {meta['seed']} and pool size "
                f"{meta['pool_size']}, this one has {self.seed} and {self.pool_size}"
            )
        self.sim.set_state(
            {
                "states": arrays["sim_states"],
                "outcome": arrays["sim_outcome"],
                "steps": arrays["sim_steps"],
                "noise_previous": arrays["sim_noise_previous"],
                "noise_rng": meta["noise_rng"],
            }
        )
        self.sides.ball = np.asarray(arrays["side_ball"]).copy()
        self.sides.goal = np.asarray(arrays["side_goal"]).copy()
        self.rng.bit_generator.state = meta["rng"]
        self._pools = {}
        for key, refills, pos in meta["pools"]:
            key = (key[0], float(key[1]), float(key[2]))
            self._pools[key] = [refills, pos, self._fill(key, refills - 1)]


def run_q_fast(
    policy: QTablePolicy,
    placements: list[Placement],
    *,
    config: SceneConfig | None = None,
    noise: FeatureNoise | None = None,
    seed: int = 0,
    sim: BatchSim | None = None,
) -> dict:
    """Greedy episodes of ``policy`` from every placement until each ends; summarise.

    The loop of ``policy_eval.run_policy_fast`` (exact features plus optional noise, observed
    ``sensor_delay`` periods late, last-seen sides per world) with the table's ``QPolicy``.
    """
    return run_policy_fast(
        QPolicy(policy), placements, config=config, noise=noise, seed=seed, sim=sim
    )


class QEvaluator:
    """``evaluate(q, persist) -> (success rate, periods)``: greedy episodes from fixed placements.

    ``periods``: the control periods the episodes took (counted as the learner's search).
    """

    def __init__(
        self,
        placements: list[Placement],
        config: SceneConfig | None = None,
        *,
        thresholds: Thresholds | None = None,
        seed: int = 0,
        threads: int | None = None,
    ) -> None:
        self.config = config or SceneConfig()
        self.thresholds = thresholds or Thresholds()
        self.placements = list(placements)
        self.seed = seed
        self.sim = BatchSim(self.config, threads=threads)

    def __call__(self, q: np.ndarray, persist: int) -> tuple[float, int]:
        """Success rate of the greedy policy of table ``q``, and the periods it took."""
        pol = QTablePolicy(q=q, thresholds=self.thresholds, persist=persist)
        out = run_q_fast(pol, self.placements, config=self.config, seed=self.seed, sim=self.sim)
        return float(out["success_rate"]), int(np.sum(out["steps"]))

    def close(self) -> None:
        """Release the thread pool."""
        self.sim.close()
