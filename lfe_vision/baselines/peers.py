"""A trained Stable-Baselines3 network as a saved policy (format ``lfe-sb3-policy``).

The peers (PPO, DQN, RecurrentPPO, ``lfe peers``) save one JSON file like every other method, so
``lfe_vision.policies`` loads them and ``lfe replay`` / ``lfe robustness --methods`` run them
with vision in the loop. The file embeds the SB3 model zip (``model.save``) as base64: the
policy registry hands factories a dict, not a path, so a zip beside the JSON could get lost or
mismatched; one file is copied, moved and checked as one.

- ``PeerRule``: the greedy network for ``n`` robots at once on feature vectors (``reset(n)``,
  ``act(vectors, ball_side, goal_side, memory)``), for
  ``lfe_tools.rollouts.policy_eval.run_policy_fast``. It encodes the features exactly as the
  environment did in training (``lfe_vision.features.encode`` with the last-seen sides, or for
  the ``"memory"`` observation ``lfe_vision.memory.encode_with_memory`` with the memory columns,
  then the fixed scale) and takes the network's deterministic action, decided at the first
  period of an episode and every ``action_repeat`` periods after it and held in between, as in
  training (``peer_config.PeerConfig.action_repeat``). What a network keeps between decisions is
  kept per robot and forgotten by ``reset(n)``: the last ``frame_stack`` observations of its
  decisions (``"stack"``, zeros before the first, as SB3's ``VecFrameStack``), or the LSTM
  state and episode starts (``recurrent_ppo``). A network has no discrete states:
  ``info["state"]`` is -1 and ``info["reason"]`` 0 (the policy itself chose, its held
  repeats included) every period.
- ``PeerController``: one robot on frames: ``Perception`` -> the same encoding -> the action.
- ``PixelPeerController``: a pixel-trained network (``CnnPolicy``) on the frame itself, resized
  as in training (``lfe_vision.features.resize_frame``); perception only reports features.

File (JSON)::

    {"format": "lfe-sb3-policy", "version": 1, "learner": "ppo" | "dqn" | "recurrent_ppo",
     "observation": "features" | "memory" | "stack" | "pixels", "frame_stack": 1 | k,
     "action_repeat": 4, "obs_scale": [9 or 20 floats] | null, "pixel_shape": [h, w] | null,
     "model_zip_b64": "...", "config": {PeerConfig}, "report": {...},
     "versions": {"stable_baselines3": ..., "torch": ...}}

``observation`` and ``frame_stack`` say what the network needs; a file without ``frame_stack``
(older than frame stacking) means 1, and ``"features"`` is the memoryless observation.

Loading reads only the network's weights from the zip (``inference_network``): a policy file
may come from someone else and never runs code. Loading needs the ``[peers]`` extra
(Stable-Baselines3 and torch); without it a load raises ``PeerPolicyError`` saying how to
install it. Inference runs on the CPU with one torch thread.
"""

from __future__ import annotations

import base64
import io
import zipfile
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lfe_vision import fileformat
from lfe_vision.actions import N_ACTIONS, Action
from lfe_vision.control import VectorController
from lfe_vision.errors import ConfigError, StateMapError
from lfe_vision.features import N_OBS, OBS_HIGH, OBS_LOW, encode, resize_frame
from lfe_vision.fileformat import check_header
from lfe_vision.jsonfile import JsonFile
from lfe_vision.memory import (
    N_OBS_MEMORY,
    OBS_MEMORY_HIGH,
    OBS_MEMORY_LOW,
    encode_with_memory,
)

FORMAT = "lfe-sb3-policy"
FORMAT_VERSION = 1
#: Divides the observation columns before the network sees them: the pixel columns by half the
#: image width (256 px), so that views in the image lie in about [-2, 2]; the ratio, flags and
#: sides are already in [-1, 1]. A fixed scale (not running statistics) keeps training and
#: replay identical and needs nothing but this constant in the file.
FEATURE_SCALE = np.array([256.0, 256.0, 256.0, 256.0, 1.0, 1.0, 1.0, 1.0, 1.0], dtype=np.float32)
#: The same for the 11 memory columns (``lfe_vision.memory.MEMORY_COLUMNS``): last-seen pixel
#: values by 256 like the features, periods and command sums by 100 (about 3 s), so that the
#: counters of an object lost for a few seconds lie in about [-4, 4].
MEMORY_SCALE = np.array(
    [256.0, 256.0, 100.0, 100.0, 100.0, 256.0, 256.0, 1.0, 100.0, 100.0, 100.0], dtype=np.float32
)
#: What a network may see, and the observation kinds that act on feature vectors.
OBSERVATIONS = ("features", "memory", "stack", "pixels")
LEARNERS = ("ppo", "dqn", "recurrent_ppo")
INSTALL_HINT = "install the peers extra: pip install -e '.[peers]' (or make peers)"
#: The member of the SB3 model zip holding the policy network's weights (a torch state dict).
WEIGHTS_MEMBER = "policy.pth"


class PeerPolicyError(StateMapError):
    """A saved peer policy is corrupted, foreign, or cannot be loaded (extra not installed)."""


def require_sb3() -> Any:
    """The ``stable_baselines3`` module, torch limited to one thread; PeerPolicyError if absent."""
    try:
        import stable_baselines3
        import torch
    except ImportError as exc:
        raise PeerPolicyError(
            f"Stable-Baselines3 peers need stable-baselines3 and torch ({exc}); {INSTALL_HINT}"
        ) from None
    torch.set_num_threads(1)
    return stable_baselines3


def learner_class(learner: str) -> Any:
    """The SB3 algorithm class of ``learner`` (``LEARNERS``; RecurrentPPO is sb3-contrib's)."""
    sb3 = require_sb3()
    if learner == "recurrent_ppo":
        try:
            from sb3_contrib import RecurrentPPO
        except ImportError as exc:
            raise PeerPolicyError(
                f"the recurrent_ppo peer needs sb3-contrib ({exc}); {INSTALL_HINT}"
            ) from None
        return RecurrentPPO
    classes = {"ppo": sb3.PPO, "dqn": sb3.DQN}
    if learner not in classes:
        raise ConfigError(f"unknown learner {learner!r}; expected one of {LEARNERS}")
    return classes[learner]


def observation_scale(observation: str) -> np.ndarray:
    """The fixed scale of one observation of ``observation`` (9 columns, or 20 with memory)."""
    if observation == "memory":
        return np.concatenate([FEATURE_SCALE, MEMORY_SCALE])
    return FEATURE_SCALE.copy()


def network_space(observation: str, scale: np.ndarray, frame_stack: int = 1) -> Any:
    """The Gymnasium ``Box`` a feature network is built on: the scaled observation, stacked.

    ``frame_stack`` observations side by side, oldest first (``VecFrameStack``'s layout).
    """
    from gymnasium import spaces

    low, high = (
        (OBS_MEMORY_LOW, OBS_MEMORY_HIGH) if observation == "memory" else (OBS_LOW, OBS_HIGH)
    )
    low, high = scale_observations(low, scale), scale_observations(high, scale)
    k = int(frame_stack)
    return spaces.Box(np.tile(low, k), np.tile(high, k), dtype=np.float32)


def scale_observations(obs: np.ndarray, scale: np.ndarray = FEATURE_SCALE) -> np.ndarray:
    """Encoded observations (N, 9 or 20) divided by ``scale`` (float32): what the network sees."""
    return (np.asarray(obs, dtype=np.float32) / np.asarray(scale, dtype=np.float32)).astype(
        np.float32
    )


def greedy_actions(model: Any, obs: np.ndarray) -> np.ndarray:
    """The network's deterministic actions (N,) int64 for a batch of observations."""
    actions, _ = model.predict(obs, deterministic=True)
    return np.asarray(actions, dtype=np.int64).reshape(len(obs))


def inference_network(peer: PeerPolicy) -> Any:
    """The policy network of a saved peer, rebuilt from our settings; only its weights are read.

    A policy file may come from someone else (docs/reliability.md, "Trust model"), so nothing
    in it may run code. SB3's ``PPO.load``/``DQN.load`` would deserialise every ``:serialized:``
    entry of the zip's ``data`` JSON with cloudpickle; instead the network is built here from
    the file's header and ``config`` (learner, observation, ``net_arch``, ``pixel_shape``: the
    ``PeerConfig`` the run trained with) on the spaces the training environment had (the
    scaled feature box of ``lfe_vision.features``, or the channel-first image SB3 trains a
    ``CnnPolicy`` on), and only ``policy.pth`` is read, with ``torch.load(weights_only=True)``
    (tensors only) and a strict ``load_state_dict`` (every weight present, of its shape). The
    ``data`` entry is never opened. The result is an SB3 ``BasePolicy``: ``predict`` as a
    model's. PeerPolicyError names what does not fit.
    """
    from lfe_vision.baselines.peer_config import PeerConfig

    require_sb3()
    import torch
    from gymnasium import spaces

    pixels = peer.observation == "pixels"
    try:
        cfg = PeerConfig.from_dict(
            {
                **peer.config,
                "learner": peer.learner,
                "observation": peer.observation,
                **({"pixel_shape": list(peer.pixel_shape)} if pixels else {}),
            }
        )
    except ConfigError as exc:
        raise PeerPolicyError(f"peer policy's config: {exc}") from None
    if pixels:
        h, w = cfg.pixel_shape
        space = spaces.Box(0, 255, (3, h, w), dtype=np.uint8)  # SB3's VecTransposeImage
    else:
        space = network_space(peer.observation, peer.obs_scale, peer.frame_stack)
    policy_class = learner_class(peer.learner).policy_aliases[cfg.policy_name]
    policy_kwargs = cfg.learner_kwargs()["policy_kwargs"]
    network = policy_class(space, spaces.Discrete(N_ACTIONS), lambda _: 0.0, **policy_kwargs)
    try:
        with zipfile.ZipFile(io.BytesIO(peer.model_zip)) as archive:
            weights = archive.read(WEIGHTS_MEMBER)
        state = torch.load(io.BytesIO(weights), map_location="cpu", weights_only=True)
        network.load_state_dict(state, strict=True)
    except Exception as exc:  # a zip, weights or shapes that do not fit: name it in one line
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PeerPolicyError(
            f"cannot load the {peer.learner} network's weights ({WEIGHTS_MEMBER}): {first}"
        ) from None
    network.set_training_mode(False)
    return network


# -- the file ----------------------------------------------------------------------------------
@dataclass(eq=False)  # holds a model and arrays: compare by identity
class PeerPolicy(JsonFile):
    """A trained SB3 model with its settings, as saved and loaded (see the module docstring)."""

    FILE_WHAT = "peer policy"
    FILE_ERROR = PeerPolicyError

    learner: str
    observation: str
    model_zip: bytes
    action_repeat: int = 1  # control periods each decision is held
    obs_scale: np.ndarray | None = None  # (9,) for features and stack, (20,) for memory
    pixel_shape: tuple[int, int] | None = None  # for pixels
    frame_stack: int = 1  # observations the network sees at once ("stack": k > 1)
    config: dict = field(default_factory=dict)
    report: dict = field(default_factory=dict)
    versions: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.learner not in LEARNERS:
            raise PeerPolicyError(f"unknown learner {self.learner!r}; expected one of {LEARNERS}")
        if (
            isinstance(self.frame_stack, bool)
            or not isinstance(self.frame_stack, (int, np.integer))
            or self.frame_stack < 1
            or (self.frame_stack > 1) != (self.observation == "stack")
        ):
            raise PeerPolicyError(
                f"frame_stack must be an int, > 1 exactly for the stack observation, got "
                f"{self.frame_stack!r} with observation {self.observation!r}"
            )
        self.frame_stack = int(self.frame_stack)
        if self.observation in ("features", "memory", "stack"):
            scale = (
                observation_scale(self.observation) if self.obs_scale is None else self.obs_scale
            )
            self.obs_scale = np.asarray(scale, dtype=np.float32)
            cols = N_OBS_MEMORY if self.observation == "memory" else N_OBS
            if self.obs_scale.shape != (cols,) or not (self.obs_scale > 0).all():
                raise PeerPolicyError(
                    f"obs_scale must be {cols} positive numbers, got {self.obs_scale.tolist()}"
                )
        elif self.observation == "pixels":
            if self.pixel_shape is None or len(self.pixel_shape) != 2:
                raise PeerPolicyError(
                    f"a pixel policy needs pixel_shape (h, w), got {self.pixel_shape!r}"
                )
            self.pixel_shape = (int(self.pixel_shape[0]), int(self.pixel_shape[1]))
        else:
            raise PeerPolicyError(
                f"unknown observation {self.observation!r}; expected one of {OBSERVATIONS}"
            )
        if not isinstance(self.model_zip, bytes) or not self.model_zip:
            raise PeerPolicyError("a peer policy needs the model's zip bytes")
        if (
            isinstance(self.action_repeat, bool)
            or not isinstance(self.action_repeat, (int, np.integer))
            or self.action_repeat < 1
        ):
            raise PeerPolicyError(f"action_repeat must be an int >= 1, got {self.action_repeat!r}")
        self.action_repeat = int(self.action_repeat)
        self._model: Any = None

    @classmethod
    def from_model(
        cls, model: Any, config: dict, *, report: dict | None = None, scale: Any = None
    ) -> PeerPolicy:
        """A policy of a trained SB3 ``model`` and the ``PeerConfig.to_dict()`` it was run with."""
        import stable_baselines3
        import torch

        buf = io.BytesIO()
        model.save(buf)
        observation = config.get("observation", "features")
        pixels = observation == "pixels"
        return cls(
            learner=config["learner"],
            observation=observation,
            model_zip=buf.getvalue(),
            action_repeat=int(config.get("action_repeat", 1)),
            obs_scale=None if pixels else scale,
            pixel_shape=tuple(config["pixel_shape"]) if pixels else None,
            frame_stack=int(config["frame_stack"]) if observation == "stack" else 1,
            config=dict(config),
            report=dict(report or {}),
            versions={
                "stable_baselines3": stable_baselines3.__version__,
                "torch": torch.__version__,
            },
        )

    def to_dict(self) -> dict[str, Any]:
        """The JSON document (see the module docstring)."""
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "learner": self.learner,
            "observation": self.observation,
            "frame_stack": self.frame_stack,
            "action_repeat": self.action_repeat,
            "obs_scale": None if self.obs_scale is None else self.obs_scale.tolist(),
            "pixel_shape": None if self.pixel_shape is None else list(self.pixel_shape),
            "model_zip_b64": base64.b64encode(self.model_zip).decode("ascii"),
            "config": self.config,
            "report": self.report,
            "versions": self.versions,
        }

    @classmethod
    def from_dict(cls, d: Any) -> PeerPolicy:
        """Inverse of ``to_dict``; PeerPolicyError naming what is wrong otherwise."""
        check_header(d, FORMAT, FORMAT_VERSION, what="peer policy", error=PeerPolicyError)
        missing = [k for k in ("learner", "observation", "model_zip_b64") if k not in d]
        if missing:
            raise PeerPolicyError(f"peer policy lacks {missing}")
        for name in ("learner", "observation", "model_zip_b64"):
            if not isinstance(d[name], str):
                raise PeerPolicyError(f"peer policy's {name} must be a string, got {d[name]!r:.80}")
        if d.get("obs_scale") is not None:
            fileformat.check_numbers(d["obs_scale"], "obs_scale", error=PeerPolicyError)
        shape = d.get("pixel_shape")
        if shape is not None and (
            not isinstance(shape, list)
            or len(shape) != 2
            or any(isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in shape)
        ):
            raise PeerPolicyError(f"pixel_shape must be two ints >= 1, got {shape!r}")
        for name in ("action_repeat", "frame_stack"):
            if name in d:
                fileformat.check_int(d[name], name, error=PeerPolicyError, minimum=1)
        for name in ("config", "report", "versions"):
            fileformat.check_object(d.get(name), name, error=PeerPolicyError)
        try:
            blob = base64.b64decode(d["model_zip_b64"], validate=True)
        except (TypeError, ValueError) as exc:
            raise PeerPolicyError(f"peer policy's model_zip_b64 is not base64: {exc}") from None
        return cls(
            learner=d["learner"],
            observation=d["observation"],
            model_zip=blob,
            action_repeat=d.get("action_repeat", 1),
            obs_scale=d.get("obs_scale"),
            pixel_shape=d.get("pixel_shape"),
            frame_stack=d.get("frame_stack", 1),  # older files: one observation
            config=dict(d.get("config") or {}),
            report=dict(d.get("report") or {}),
            versions=dict(d.get("versions") or {}),
        )


    # -- the network -------------------------------------------------------------------------
    def model(self) -> Any:
        """The network for inference (built once, on the CPU): see ``inference_network``."""
        if self._model is None:
            self._model = inference_network(self)
        return self._model

    def rule(self) -> PeerRule:
        """The vectorised greedy rule on feature vectors (all but pixel policies)."""
        if self.observation == "pixels":
            raise ConfigError(
                f"a {self.observation} policy acts on frames, not feature vectors; run it "
                "with vision in the loop (lfe replay)"
            )
        return PeerRule(
            self.model(),
            self.obs_scale,
            action_repeat=self.action_repeat,
            observation=self.observation,
            frame_stack=self.frame_stack,
            recurrent=self.learner == "recurrent_ppo",
        )


# -- decision rules and controllers --------------------------------------------------------------
class PeerRule:
    """The network's greedy action for ``n`` robots at once (see the module docstring)."""

    def __init__(
        self,
        model: Any,
        scale: np.ndarray | None = None,
        *,
        action_repeat: int = 1,
        observation: str = "features",
        frame_stack: int = 1,
        recurrent: bool = False,
    ) -> None:
        if observation not in OBSERVATIONS or observation == "pixels":
            raise ConfigError(f"PeerRule acts on feature vectors, got observation {observation!r}")
        self.model = model
        self.observation = observation
        self.scale = (
            observation_scale(observation) if scale is None else np.asarray(scale, np.float32)
        )
        self.action_repeat = int(action_repeat)
        self.frame_stack = int(frame_stack) if observation == "stack" else 1
        self.recurrent = bool(recurrent)
        self.reset(1)

    @classmethod
    def of(cls, model: Any, config: Any) -> PeerRule:
        """The rule of a ``PeerConfig``'s network (its observation, stack, repeat, learner)."""
        return cls(
            model,
            observation_scale(config.observation),
            action_repeat=config.action_repeat,
            observation=config.observation,
            frame_stack=config.stacked,
            recurrent=config.learner == "recurrent_ppo",
        )

    def reset(self, n: int) -> None:
        """New episodes for ``n`` robots: forget the stacked frames and the LSTM state."""
        self.n = int(n)
        self.periods = 0  # periods acted this episode (all robots start together)
        self.action = np.full(self.n, int(Action.SS), dtype=np.int64)
        self.frames: np.ndarray | None = None  # (n, frame_stack, columns), oldest first
        self.state: Any = None  # the LSTM's (h, c), None = zeros
        self.starts = np.ones(self.n, dtype=bool)  # episode starts at the next decision

    def observations(
        self,
        vectors: np.ndarray,
        ball_side: np.ndarray,
        goal_side: np.ndarray,
        memory: np.ndarray | None = None,
    ) -> np.ndarray:
        """One observation per robot (N, 9 or 20): the environment's encoding, scaled."""
        if self.observation == "memory":
            if memory is None:
                raise ConfigError("a memory policy needs the memory columns (n, 11) to act")
            obs = encode_with_memory(vectors, ball_side, goal_side, memory)
        else:
            obs = encode(vectors, ball_side, goal_side)
        return scale_observations(obs, self.scale)

    def network_input(self, obs: np.ndarray) -> np.ndarray:
        """What the network sees at this decision: ``obs``, or the last ``frame_stack`` of them."""
        if self.frame_stack == 1:
            return obs
        if self.frames is None:
            self.frames = np.zeros((len(obs), self.frame_stack, obs.shape[1]), dtype=np.float32)
        self.frames[:, :-1] = self.frames[:, 1:]
        self.frames[:, -1] = obs
        return self.frames.reshape(len(obs), -1).copy()

    def decide(self, x: np.ndarray) -> np.ndarray:
        """The network's deterministic actions (N,) for its inputs ``x`` (the LSTM steps on)."""
        if not self.recurrent:
            return greedy_actions(self.model, x)
        actions, self.state = self.model.predict(
            x, state=self.state, episode_start=self.starts, deterministic=True
        )
        self.starts = np.zeros(len(x), dtype=bool)
        return np.asarray(actions, dtype=np.int64).reshape(len(x))

    def act(
        self,
        vectors: np.ndarray,
        ball_side: np.ndarray,
        goal_side: np.ndarray,
        memory: np.ndarray | None = None,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Actions (n,) for vectors (n, 5), sides, memory (n, 11); info: state -1, reason 0.

        The network decides when ``periods % action_repeat == 0`` and the action is held
        otherwise. Called with another number of robots than ``reset`` gave, it starts anew.
        """
        vectors = np.atleast_2d(vectors)
        n = len(vectors)
        if len(self.action) != n:
            self.reset(n)
        if self.periods % self.action_repeat == 0:
            obs = self.observations(vectors, ball_side, goal_side, memory)
            self.action = self.decide(self.network_input(obs))
        self.periods += 1
        actions = self.action.copy()
        return actions, {
            "state": np.full(n, -1, dtype=np.int64),  # a network: no discrete states
            "reason": np.zeros(n, dtype=np.int64),  # control.REASON_STATE: the policy chose
        }


class PeerController(VectorController):
    """One robot on frames: ``Perception`` -> the training encoding -> the network's action."""

    def __init__(self, policy: PeerPolicy, perception: Any) -> None:
        self.policy = policy
        super().__init__(policy.rule(), perception)

    def describe(self, state: int, info: dict[str, np.ndarray]) -> dict[str, Any]:
        """No level (a network has no states); the policy itself chose."""
        return {"level": None, "learner": self.policy.learner, **super().describe(state, info)}


class PixelPeerController:
    """One robot on frames for a pixel-trained network: the resized frame -> the action.

    ``perception`` (if given) only reports the features in ``info`` (recordings plot them);
    the network never sees them.
    """

    def __init__(self, policy: PeerPolicy, perception: Any = None) -> None:
        if policy.observation != "pixels":
            raise ConfigError(f"expected a pixel policy, got observation {policy.observation!r}")
        self.policy = policy
        self.model = policy.model()
        self.perception = perception
        self.reset()

    def reset(self) -> None:
        """Start a new episode."""
        self.periods = 0
        self.action = int(Action.SS)
        if hasattr(self.perception, "reset"):
            self.perception.reset()

    def act(self, frame: np.ndarray) -> tuple[Action, dict[str, Any]]:
        """The network's greedy action for the RGB ``frame`` (held ``action_repeat`` periods)."""
        if self.periods % self.policy.action_repeat == 0:
            obs = resize_frame(np.asarray(frame), self.policy.pixel_shape)[None]
            self.action = int(greedy_actions(self.model, obs)[0])
        self.periods += 1
        action = self.action
        if not 0 <= action < N_ACTIONS:  # pragma: no cover - a Discrete(9) network
            raise ConfigError(f"network chose action {action}, expected 0..{N_ACTIONS - 1}")
        features = self.perception.extract(frame) if self.perception is not None else None
        return Action(action), {
            "features": features,
            "state": -1,
            "level": None,
            "learner": self.policy.learner,
            "reason": "state",
        }


def controller_factory(d: dict, perception: Any, policy: dict | None = None) -> Any:
    """``lfe_vision.policies`` factory for ``lfe-sb3-policy`` files (no decision-rule options)."""
    from lfe_vision.policies import no_policy_options

    no_policy_options("peer", policy)
    peer = PeerPolicy.from_dict(d)
    if peer.observation == "pixels":
        return PixelPeerController(peer, perception)
    return PeerController(peer, perception)


def rule_factory(d: dict, policy: dict | None = None) -> PeerRule:
    """The vectorised greedy rule of a saved features network (``lfe_vision.policies.FORMATS``)."""
    from lfe_vision.policies import no_policy_options

    no_policy_options("peer", policy)
    return PeerPolicy.from_dict(d).rule()
