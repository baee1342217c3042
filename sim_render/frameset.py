"""Seeded sets of rendered evaluation frames with segmentation and exact ground truth.

Used by the perception tests, ``lfe tune`` and ``lfe bench perception``. One call renders ``n``
frames of a mix of placement kinds (the fractions are ``DEFAULT_MIX``):

- ``visible``: ``PlacementSampler(kind="visible")`` over the whole difficulty range: ball and
  goal both in view;
- ``anywhere``: ``PlacementSampler(kind="anywhere")``: often nothing or only one object in view;
- ``ball_border``: a ``visible`` placement with the robot's yaw turned so that the ball's centre
  lands at ``|u|`` in [180, 330] px: balls cut by the left or right image border;
- ``goal_border``: the yaw turned so that one pole lands at ``|u|`` in [200, 300] px: partial goals
  with a pole at or outside the border (replaced by the crossbar's visible end);
- ``near_goal``: the robot 0.2-0.6 m in front of the goal line, facing it: the crossbar spans the
  image and the poles are often out of view.

Each frame gets a mild appearance randomisation (``Appearance.sample``: light +-20 %, every colour
channel +-10 %, Gaussian pixel noise of 2 grey levels) unless ``appearance=False``. Frames are
stills: a preset's camera model applies without motion blur (``sim_render.sensor``). The same
``seed`` gives the same frames, bit for bit.

Example::

    fs = render_frameset(300, seed=0)
    fs.frames.shape, fs.truth.shape  # (300, 480, 512, 3), (300, 5)
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from lfe_vision.errors import ConfigError, check_keys
from lfe_vision.features import Features, stack
from sim_render.appearance import Appearance, AppearanceApplier, add_pixel_noise
from sim_render.camera import GroundTruth
from sim_render.config import SceneConfig
from sim_render.placement import Placement, PlacementSampler
from sim_render.presets import AppearancePreset
from sim_render.presets import preset as resolve_preset
from sim_render.render import Renderer
from sim_render.rig import AppearanceRig
from sim_render.sim import SoccerSim

#: Fractions of the placement kinds in a frame set (see the module docstring).
DEFAULT_MIX: dict[str, float] = {
    "visible": 0.40,
    "anywhere": 0.15,
    "ball_border": 0.15,
    "goal_border": 0.15,
    "near_goal": 0.15,
}
KINDS = tuple(DEFAULT_MIX)

#: Second seed word of the stream a preset draws its per-frame factors and sensor noise from.
LOOK_STREAM = 25

_YAW_GRID = np.radians(np.linspace(-75.0, 75.0, 301))  # candidate yaw offsets for border kinds


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class EvalFrame:
    """One rendered frame with its segmentation, ground truth and how it was made."""

    frame: np.ndarray  # (H, W, 3) uint8 RGB
    segmentation: np.ndarray | None  # (H, W) uint8 labels (sim_render.render.SEG_*)
    features: Features  # exact ground truth (sides from this view only)
    geometry: GroundTruth  # the exact geometry behind ``features`` (one row)
    placement: Placement
    kind: str
    appearance: Appearance
    look: dict = field(default_factory=dict)  # what the preset drew (sim_render.rig), {} if nothing


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class FrameSet:
    """A batch of evaluation frames as arrays (frames, labels, truth) plus per-frame records."""

    frames: np.ndarray  # (N, H, W, 3) uint8
    segmentation: np.ndarray | None  # (N, H, W) uint8
    truth: np.ndarray  # (N, 5) float64, NaN where not visible
    ball_visible: np.ndarray  # (N,) bool
    goal_visible: np.ndarray  # (N,) bool
    features: tuple[Features, ...]
    geometry: tuple[GroundTruth, ...]
    placements: tuple[Placement, ...]
    kinds: tuple[str, ...]
    appearances: tuple[Appearance, ...]
    seed: int
    preset: str = "studio"
    looks: tuple[dict, ...] = ()  # per frame: what the preset drew ({} for studio)

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> EvalFrame:
        seg = None if self.segmentation is None else self.segmentation[i]
        return EvalFrame(
            self.frames[i],
            seg,
            self.features[i],
            self.geometry[i],
            self.placements[i],
            self.kinds[i],
            self.appearances[i],
            self.looks[i] if self.looks else {},
        )

    def __iter__(self) -> Iterator[EvalFrame]:
        return (self[i] for i in range(len(self)))


def _check_mix(mix: Mapping[str, float]) -> dict[str, float]:
    check_keys(mix, KINDS, what="frame kind")
    if any(not math.isfinite(v) or v < 0 for v in mix.values()) or sum(mix.values()) <= 0:
        raise ConfigError(f"mix fractions must be >= 0 with a positive sum, got {dict(mix)!r}")
    total = float(sum(mix.values()))
    return {k: float(v) / total for k, v in mix.items()}


def _kind_counts(n: int, mix: dict[str, float]) -> list[str]:
    """Kinds for ``n`` frames in the given proportions (largest remainders), in a fixed order."""
    raw = {k: n * f for k, f in mix.items()}
    counts = {k: int(math.floor(v)) for k, v in raw.items()}
    rest = n - sum(counts.values())
    for k in sorted(raw, key=lambda k: counts[k] - raw[k])[:rest]:
        counts[k] += 1
    return [k for k in KINDS if k in counts for _ in range(counts[k])]


class _PlacementMaker:
    """Draws placements of every kind from one seeded stream."""

    def __init__(self, sim: SoccerSim, rng: np.random.Generator) -> None:
        self.sim = sim
        self.cfg = sim.config
        self.rng = rng
        self.visible = PlacementSampler(self.cfg, "visible")
        self.anywhere = PlacementSampler(self.cfg, "anywhere")

    def _seed(self) -> int:
        return int(self.rng.integers(0, 2**31 - 1))

    def _turned(self, p: Placement, target_u: float, pole: int | None) -> Placement:
        """``p`` with the yaw (from a grid of offsets) that puts the object closest to target_u."""
        n = len(_YAW_GRID)
        robot = np.tile(p.robot, (n, 1))
        robot[:, 2] = p.robot_yaw + _YAW_GRID
        ball = np.tile([p.ball_x, p.ball_y, self.cfg.ball_radius], (n, 1))
        gt = self.sim.camera.compute(robot, ball)
        u = gt.ball.u if pole is None else gt.poles[pole].u
        err = np.abs(np.nan_to_num(u, nan=1e9) - target_u)
        k = int(np.argmin(err))
        return Placement(p.robot_x, p.robot_y, float(robot[k, 2]), p.ball_x, p.ball_y)

    def make(self, kind: str) -> Placement:
        rng = self.rng
        if kind == "visible":
            return self.visible.sample(1, self._seed())[0]
        if kind == "anywhere":
            return self.anywhere.sample(1, self._seed())[0]
        if kind == "ball_border":
            p = self.visible.sample(1, self._seed())[0]
            return self._turned(p, float(rng.choice([-1, 1]) * rng.uniform(180, 330)), None)
        if kind == "goal_border":
            p = self.visible.sample(1, self._seed())[0]
            pole = int(rng.integers(0, 2))
            return self._turned(p, float(rng.choice([-1, 1]) * rng.uniform(200, 300)), pole)
        # near_goal: robot close to the goal line facing it, ball somewhere in front of the robot.
        cfg = self.cfg
        gx = cfg.goal_line_x
        dist = rng.uniform(0.2, 0.6)
        ry = rng.uniform(-0.8, 0.8)
        yaw = rng.uniform(-1, 1) * math.radians(45)
        rx = gx - dist
        ahead = rng.uniform(0.25, 1.2)
        side = rng.uniform(-1, 1) * math.radians(50)
        bx = min(rx + ahead * math.cos(yaw + side), gx - cfg.ball_radius - 0.06)
        by = float(
            np.clip(
                ry + ahead * math.sin(yaw + side),
                -0.5 * cfg.field_width + 0.2,
                0.5 * cfg.field_width - 0.2,
            )
        )
        if math.hypot(bx - rx, by - ry) < 0.3:  # keep the ball off the robot: put it aside
            by = ry + 0.35 * (1 if by >= ry else -1)
        return Placement(float(rx), float(ry), float(yaw), float(bx), float(by))


def iter_frames(
    n: int,
    seed: int = 0,
    *,
    scene: SceneConfig | None = None,
    mix: Mapping[str, float] | None = None,
    appearance: bool = True,
    segmentation: bool = True,
    preset: str | AppearancePreset | None = None,
) -> Iterator[EvalFrame]:
    """Render ``n`` evaluation frames one by one (see the module docstring).

    Args:
        n: number of frames.
        seed: seeds placements, appearance and pixel noise.
        scene: the scene (default ``SceneConfig()``).
        mix: fractions per kind (default ``DEFAULT_MIX``); frames come kind after kind in the
            order of ``KINDS``, with the kinds interleaved by a seeded shuffle.
        appearance: randomise light, colours and add pixel noise (else the scene's own look).
        segmentation: also render the segmentation labels (about 10 ms a frame).
        preset: the look (``sim_render.presets``; studio when None). Its per-episode factors
            and its camera model draw from their own stream (seeded by ``seed``), so every
            preset sees the same placements and studio frames are unchanged.
    """
    if not isinstance(n, int) or n < 0:
        raise ConfigError(f"n must be an int >= 0, got {n!r}")
    fractions = _check_mix(DEFAULT_MIX if mix is None else mix)
    rng = np.random.default_rng(seed)
    kinds = _kind_counts(n, fractions)
    rng.shuffle(kinds)
    sim = SoccerSim(scene, preset)
    look_rng = np.random.default_rng([seed, LOOK_STREAM])
    rig = AppearanceRig(sim)
    maker = _PlacementMaker(sim, rng)
    applier = AppearanceApplier(sim.model)
    renderer = Renderer(sim.model, sim.config)
    try:
        for kind in kinds:
            placement = maker.make(kind)
            look = Appearance.sample(rng) if appearance else Appearance()
            episode = rig.draw(look_rng)
            if sim.appearance.varies:
                applier.rebase()
            applier.apply(look)
            features = sim.reset(placement)
            geometry = sim.camera.compute(sim.robot.copy(), sim.ball.copy())
            frame = add_pixel_noise(renderer.render(sim.data), look.noise_sigma, rng)
            frame = episode.sensor.apply(frame, look_rng)  # a still: no motion blur
            seg = renderer.segmentation(sim.data) if segmentation else None
            yield EvalFrame(frame, seg, features, geometry, placement, kind, look, episode.record)
    finally:
        applier.apply(Appearance())
        renderer.close()


def render_frameset(
    n: int,
    seed: int = 0,
    *,
    scene: SceneConfig | None = None,
    mix: Mapping[str, float] | None = None,
    appearance: bool = True,
    segmentation: bool = True,
    preset: str | AppearancePreset | None = None,
) -> FrameSet:
    """Render ``n`` evaluation frames into arrays; arguments as for ``iter_frames``."""
    cfg = scene or SceneConfig()
    shape = (cfg.image_height, cfg.image_width)
    frames = np.empty((n,) + shape + (3,), dtype=np.uint8)
    segs = np.empty((n,) + shape, dtype=np.uint8) if segmentation else None
    records = []
    frame_iter = iter_frames(
        n,
        seed,
        scene=scene,
        mix=mix,
        appearance=appearance,
        segmentation=segmentation,
        preset=preset,
    )
    for i, r in enumerate(frame_iter):
        frames[i] = r.frame
        if segs is not None:
            segs[i] = r.segmentation
        records.append(r)
    feats = tuple(r.features for r in records)
    return FrameSet(
        frames=frames,
        segmentation=segs,
        truth=stack(feats),
        ball_visible=np.array([f.ball_visible for f in feats], dtype=bool),
        goal_visible=np.array([f.goal_visible for f in feats], dtype=bool),
        features=feats,
        geometry=tuple(r.geometry for r in records),
        placements=tuple(r.placement for r in records),
        kinds=tuple(r.kind for r in records),
        appearances=tuple(r.appearance for r in records),
        seed=seed,
        preset=resolve_preset(preset).name,
        looks=tuple(r.look for r in records),
    )


__all__ = ["DEFAULT_MIX", "EvalFrame", "FrameSet", "KINDS", "iter_frames", "render_frameset"]
