"""Per-episode appearance: draws a preset's varying factors and writes them into the model.

``AppearanceRig(sim)`` remembers the compiled model's original lights, floor material, camera
and distractor poses; ``draw(rng)`` restores them, draws this episode's factors (distractor
positions; for ``randomized`` also floor texture, lights, ambient, camera pose and fovy, and
the camera model) and applies them in place, then refreshes the simulator's ground-truth camera
so features stay exact for the jittered camera. It returns an ``EpisodeLook``: the sensor model
to apply to this episode's frames and a JSON-friendly record of what was drawn.

Nothing is drawn for a preset that does not vary (``studio``, ``field``, ``dim``, ``sun``), so
the caller's generator is untouched and studio frames stay byte-identical.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from sim_render.gl import mujoco
from sim_render.presets import DISTRACTOR_PREFIX, RANDOM_RANGES, temperature_rgb
from sim_render.scene import CAMERA_NAME
from sim_render.scene_looks import FLOOR_VARIANTS
from sim_render.sensor import SensorModel
from sim_render.sim import SoccerSim

#: Distance of a distractor's centre outside the field lines, m (the robot may drive up to
#: ``field_margin`` = 0.3 m outside the field; distractors stay clear of it).
DISTRACTOR_GAP = (0.55, 1.4)


@dataclass(frozen=True)
class EpisodeLook:
    """What one episode looks like beyond the compiled preset."""

    sensor: SensorModel = field(default_factory=SensorModel)
    record: dict[str, Any] = field(default_factory=dict)


class AppearanceRig:
    """Applies a preset's per-episode factors to one simulator's model (module docstring)."""

    def __init__(self, sim: SoccerSim) -> None:
        self.sim = sim
        self.preset = sim.appearance
        m = sim.model
        self._cam = m.camera(CAMERA_NAME).id
        self._cam0 = (
            m.cam_pos[self._cam].copy(),
            m.cam_quat[self._cam].copy(),
            float(m.cam_fovy[self._cam]),
        )
        self._lights0 = {
            k: getattr(m, k).copy()
            for k in (
                "light_dir",
                "light_pos",
                "light_diffuse",
                "light_specular",
                "light_castshadow",
            )
        }
        self._ambient0 = m.vis.headlight.ambient.copy()
        self._floor = m.material("floor").id
        self._floor0 = (
            m.mat_texid[self._floor].copy(),
            m.mat_rgba[self._floor].copy(),
            m.mat_texrepeat[self._floor].copy(),
        )
        self._distractors = [
            (g, self.preset.distractors[i])
            for i, g in enumerate(
                g for g in range(m.ngeom) if m.geom(g).name.startswith(DISTRACTOR_PREFIX)
            )
        ]

    def _restore(self) -> None:
        m = self.sim.model
        pos, quat, fovy = self._cam0
        m.cam_pos[self._cam], m.cam_quat[self._cam], m.cam_fovy[self._cam] = pos, quat, fovy
        for k, v in self._lights0.items():
            getattr(m, k)[:] = v
        m.vis.headlight.ambient[:] = self._ambient0
        texid, rgba, rep = self._floor0
        m.mat_texid[self._floor], m.mat_rgba[self._floor], m.mat_texrepeat[self._floor] = (
            texid,
            rgba,
            rep,
        )

    def draw(self, rng: np.random.Generator) -> EpisodeLook:
        """Draw and apply this episode's factors; the preset's fixed look when it does not vary."""
        look = self.preset
        if not look.varies:
            return EpisodeLook(look.sensor, {})
        self._restore()
        record: dict[str, Any] = {"appearance": look.name}
        if self._distractors:
            record["distractors"] = self._place_distractors(rng)
        sensor = look.sensor
        if look.randomized:
            record.update(self._randomize_scene(rng))
            sensor = _random_sensor(rng)
            record["sensor"] = asdict(sensor)
        if look.camera.active:
            record["camera"] = self._jitter_camera(rng)
        self.sim.refresh_camera()
        return EpisodeLook(sensor, record)

    def _place_distractors(self, rng: np.random.Generator) -> list[list[float]]:
        """Each distractor on a random side of the field, outside the lines; returns x, y, yaw."""
        m, cfg = self.sim.model, self.sim.config
        fl, fw = 0.5 * cfg.field_length, 0.5 * cfg.field_width
        out = []
        for g, d in self._distractors:
            side = int(rng.integers(0, 4))
            gap = rng.uniform(*DISTRACTOR_GAP)
            if side == 0:  # behind the goal
                x, y = fl + gap, rng.uniform(-fw, fw)
            elif side == 3:  # behind the robot's half
                x, y = -fl - gap, rng.uniform(-fw, fw)
            else:  # along a side line
                x, y = rng.uniform(-fl, fl + 1.0), (fw + gap) * (1 if side == 1 else -1)
            yaw = rng.uniform(-math.pi, math.pi)
            m.geom_pos[g] = (x, y, d.half_height)
            m.geom_quat[g] = _yaw_quat(yaw) if d.shape == "box" else (1.0, 0.0, 0.0, 0.0)
            out.append([round(float(x), 4), round(float(y), 4), round(float(yaw), 4)])
        return out

    def _randomize_scene(self, rng: np.random.Generator) -> dict[str, Any]:
        """Floor texture, key and fill light, ambient (RANDOM_RANGES)."""
        m = self.sim.model
        r = RANDOM_RANGES
        floor = FLOOR_VARIANTS[int(rng.integers(0, len(FLOOR_VARIANTS)))]
        v = m.material(floor).id
        m.mat_texid[self._floor] = m.mat_texid[v]
        m.mat_rgba[self._floor] = m.mat_rgba[v]
        m.mat_texrepeat[self._floor] = m.mat_texrepeat[v]
        elev = math.radians(rng.uniform(*r["light_elevation_deg"]))
        azim = math.radians(rng.uniform(*r["light_azimuth_deg"]))
        direction = (
            -math.cos(elev) * math.cos(azim),
            -math.cos(elev) * math.sin(azim),
            -math.sin(elev),
        )
        kelvin = rng.uniform(*r["colour_temperature_k"])
        intensity = rng.uniform(*r["light_intensity"])
        colour = np.asarray(temperature_rgb(kelvin)) * intensity
        shadow = bool(rng.random() < r["shadow_probability"])
        fill = rng.uniform(*r["fill_light_intensity"])
        ambient = rng.uniform(*r["ambient"])
        m.light_dir[0] = direction
        m.light_diffuse[0] = colour
        m.light_castshadow[0] = shadow
        if m.nlight > 1:
            m.light_diffuse[1] = fill
        m.vis.headlight.ambient[:] = ambient
        return {
            "floor": floor.removeprefix("floor_"),
            "light_dir": [round(float(x), 4) for x in direction],
            "light_rgb": [round(float(x), 4) for x in colour],
            "colour_temperature_k": round(float(kelvin), 1),
            "castshadow": shadow,
            "fill_light": round(float(fill), 4),
            "ambient": round(float(ambient), 4),
        }

    def _jitter_camera(self, rng: np.random.Generator) -> dict[str, float]:
        """Tilt about the camera's own x axis, height and fovy: uniform, +- the jitter."""
        m, j = self.sim.model, self.preset.camera
        dtilt = rng.uniform(-j.tilt_deg, j.tilt_deg)
        dh = rng.uniform(-j.height_m, j.height_m)
        dfovy = rng.uniform(-j.fovy_deg, j.fovy_deg)
        pos, quat, fovy = self._cam0
        half = 0.5 * math.radians(dtilt)
        rot = np.array([math.cos(half), math.sin(half), 0.0, 0.0])
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, quat, rot)
        m.cam_quat[self._cam] = q
        m.cam_pos[self._cam] = pos + np.array([0.0, 0.0, dh])
        m.cam_fovy[self._cam] = fovy + dfovy
        return {
            "tilt_deg": round(float(dtilt), 4),
            "height_m": round(float(dh), 5),
            "fovy_deg": round(float(dfovy), 4),
        }


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


def _random_sensor(rng: np.random.Generator) -> SensorModel:
    """A camera model drawn from RANDOM_RANGES."""
    r = RANDOM_RANGES
    wb = r["white_balance"]
    q = int(rng.integers(r["jpeg_quality"][0], r["jpeg_quality"][1] + 1))
    exposure = float(rng.uniform(*r["exposure"]))
    return SensorModel(
        exposure=exposure,
        shutter_ms=r["shutter_ms_per_exposure"] * exposure,
        white_balance=(float(1 + rng.uniform(-wb, wb)), 1.0, float(1 + rng.uniform(-wb, wb))),
        vignetting=float(rng.uniform(*r["vignetting"])),
        shot_noise_gain=float(rng.uniform(*r["shot_noise_gain"])),
        read_noise=float(rng.uniform(*r["read_noise"])),
        jpeg_quality=None if q >= 100 else q,
    )


_RIGS: weakref.WeakKeyDictionary[SoccerSim, AppearanceRig] = weakref.WeakKeyDictionary()


def rig_for(sim: SoccerSim) -> AppearanceRig:
    """The one rig of ``sim`` (made on first use, so it remembers the model's original look)."""
    rig = _RIGS.get(sim)
    if rig is None:
        rig = _RIGS[sim] = AppearanceRig(sim)
    return rig


__all__ = ["AppearanceRig", "EpisodeLook", "rig_for"]
