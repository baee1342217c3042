"""Configuration of the perception pipeline: colour thresholds, detection grid, fit and sizes.

``PerceptionConfig`` is a frozen dataclass validated in ``__post_init__`` (a bad value raises
``ConfigError`` naming the key and the value) and round-trips through JSON exactly
(``to_json``/``from_json``, ``save``/``load``).

Colours are boxes in OpenCV's 8-bit HSV space (``cv2.COLOR_RGB2HSV``: hue 0..179 in units of
2 degrees, saturation and value 0..255). A hue range with ``h_lo > h_hi`` wraps through 0, as the
red ball needs (hue about 178..3).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from lfe_vision.errors import ConfigError, check_keys
from lfe_vision.features import IMAGE_HEIGHT, IMAGE_WIDTH
from lfe_vision.fileformat import check_header
from lfe_vision.jsonfile import read_json, write_text_atomic

#: Focal length (px) of the default camera: ``0.5 * H / tan(fovy / 2)`` with fovy = 70 deg, H = 480.
DEFAULT_FOCAL_PX = 0.5 * IMAGE_HEIGHT / math.tan(math.radians(70.0) / 2.0)

FORMAT = "lfe-perception-config"
FORMAT_VERSION = 1


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class HsvRange:
    """A box in 8-bit HSV, all bounds inclusive.

    Hue ``h_lo..h_hi`` (wrapping through 0 when ``h_lo > h_hi``), saturation ``s_min..s_max``,
    value ``v_min..v_max``.
    """

    h_lo: int
    h_hi: int
    s_min: int = 0
    s_max: int = 255
    v_min: int = 0
    v_max: int = 255

    def __post_init__(self) -> None:
        for name, hi in (
            ("h_lo", 179),
            ("h_hi", 179),
            ("s_min", 255),
            ("s_max", 255),
            ("v_min", 255),
            ("v_max", 255),
        ):
            value = getattr(self, name)
            if not _is_int(value) or not 0 <= value <= hi:
                raise ConfigError(f"HsvRange.{name} must be an int in [0, {hi}], got {value!r}")
        if self.s_min > self.s_max:
            raise ConfigError(f"HsvRange s_min ({self.s_min}) must be <= s_max ({self.s_max})")
        if self.v_min > self.v_max:
            raise ConfigError(f"HsvRange v_min ({self.v_min}) must be <= v_max ({self.v_max})")

    @property
    def wraps(self) -> bool:
        """True when the hue range runs through 0 (``h_lo..179`` and ``0..h_hi``)."""
        return self.h_lo > self.h_hi

    def bounds(self) -> list[tuple[tuple[int, int, int], tuple[int, int, int]]]:
        """One or two ``(lower, upper)`` triples for ``cv2.inRange``."""
        return list(self.cv_bounds)

    @cached_property
    def cv_bounds(self) -> tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...]:
        """``bounds()`` as a tuple, computed once."""
        if self.wraps:
            pairs = [
                ((self.h_lo, self.s_min, self.v_min), (179, self.s_max, self.v_max)),
                ((0, self.s_min, self.v_min), (self.h_hi, self.s_max, self.v_max)),
            ]
        else:
            pairs = [((self.h_lo, self.s_min, self.v_min), (self.h_hi, self.s_max, self.v_max))]
        return tuple(pairs)


@dataclass(frozen=True)
class SmoothingConfig:
    """Kalman smoothing of the feature vector (constant velocity), off by default.

    ``process_var``: white-noise acceleration variance (px^2 / frame^4; the orientation feature
    is scaled by ``orient_scale`` px first). ``measurement_var``: px^2. A missed detection runs
    predict-only steps for at most ``max_missed`` frames (the object stays "visible" with the
    predicted values); after that it is reported lost, and the next detection re-initialises the
    filter. A detection whose normalised innovation squared exceeds ``reset_gate`` (a jump, e.g.
    a pole leaving the image) also re-initialises it; ``None`` disables the gate.
    ``lead_frames``: report the estimate extrapolated this many frames ahead (``p + lead v``),
    to compensate a known sensor delay; 0 reports the current estimate.
    """

    enabled: bool = False
    process_var: float = 4.0
    measurement_var: float = 1.0
    max_missed: int = 5
    reset_gate: float | None = 50.0
    orient_scale: float = 100.0
    lead_frames: int = 0

    def __post_init__(self) -> None:
        if not _is_int(self.lead_frames) or not 0 <= self.lead_frames <= 30:
            raise ConfigError(
                f"smoothing.lead_frames must be an int in [0, 30], got {self.lead_frames!r}"
            )
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"smoothing.enabled must be a bool, got {self.enabled!r}")
        for name in ("process_var", "measurement_var", "orient_scale"):
            value = getattr(self, name)
            if not _is_number(value) or value <= 0:
                raise ConfigError(
                    f"smoothing.{name} must be a positive finite number, got {value!r}"
                )
        if not _is_int(self.max_missed) or not 0 <= self.max_missed <= 1000:
            raise ConfigError(
                f"smoothing.max_missed must be an int in [0, 1000], got {self.max_missed!r}"
            )
        if self.reset_gate is not None and (
            not _is_number(self.reset_gate) or self.reset_gate <= 0
        ):
            raise ConfigError(
                f"smoothing.reset_gate must be a positive number or None, got {self.reset_gate!r}"
            )


def load_smoothing(path: str | Path) -> dict[str, Any]:
    """Read a JSON object of ``SmoothingConfig`` fields (``lfe robustness --kalman``).

    Returns the fields as given, after checking them: ConfigError naming the file when it is
    missing or not JSON, not an object, holds an unknown field or a bad value.
    """
    values = read_json(path, what="Kalman settings file", error=ConfigError)
    if not isinstance(values, dict):
        raise ConfigError(
            f"{path}: Kalman settings must be a JSON object of SmoothingConfig fields, "
            f"got {type(values).__name__}"
        )
    known = (f.name for f in dataclasses.fields(SmoothingConfig))
    check_keys(values, known, what="SmoothingConfig", source=str(path))
    try:
        SmoothingConfig(**values)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return values


def _default_ball() -> HsvRange:
    return HsvRange(h_lo=168, h_hi=14, s_min=120, v_min=30)


def _default_goal() -> HsvRange:
    return HsvRange(h_lo=96, h_hi=136, s_min=120, v_min=30)


@dataclass(frozen=True)
class PerceptionConfig:
    """Every parameter of ``lfe_vision.perception`` (see the module docstring for colours).

    Attributes:
        image_width: expected frame width (px); other sizes are rejected.
        image_height: expected frame height (px).
        ball_hsv: colour box of the red ball (include its shaded lower half: low ``v_min``).
        goal_hsv: colour box of the blue goal.
        grid_step: step (px) of the coarse detection grid; edges are then refined at full
            resolution near the coarse outline.
        focal_px: focal length (px) of the camera, for the perspective-exact ball fit (the
            silhouette of a sphere is the ellipse cut by a circular cone of rays); ``None`` fits
            a plain circle in the image instead.
        min_ball_area: visible ball area (px^2) below which the ball counts as not visible.
        min_pole_height: visible pole height (px) below which a pole is not visible.
        min_crossbar_length: visible crossbar length (px along u) for the goal to count as
            visible on the crossbar alone.
        pole_run_ratio: a goal pixel is a pole pixel when its vertical run of goal pixels is at
            least this many times its horizontal run (poles are upright, the crossbar is not).
        pole_aspect: height / width of a pole in the image on the optical axis (the goal's
            proportions, 0.3 m / 0.05 m, plus perspective); at horizontal position ``u`` it is
            ``pole_aspect / sqrt(1 + (u / focal_px)^2)`` (poles look wider towards the
            border). Used to place the top of a pole that leaves the image sideways where no
            crossbar shows it, and to complete a pole hidden behind the ball when the other
            pole cannot tell.
        fit_trim_px: edge points further than this from the first ball fit are dropped before
            the final fit (other red things touching the ball).
        min_pole_aspect: a pole whole in the image (not cut by a border) is visible only when
            it is at least this many widths tall (a pole is about ``pole_aspect``; a blue bag or
            robot is 1-3); 0 turns the check off.
        min_crossbar_aspect: the crossbar is visible only when its visible length is at least
            this many times its thickness (a blue box is about 2); 0 turns the check off.
        ball_floor: the floor prior of balls cut by the image border (``floor_prior``): the
            vector ``m`` with ``sin(alpha) = m . c`` for a ball on the floor (angular radius
            ``alpha``, unit ray ``c`` to its centre), learned from whole balls by ``lfe tune``;
            ``None`` (the default) fits cut balls from their arc alone. Needs ``focal_px``.
        ball_floor_spread: the prior's relative spread (its weight against the edge points).
        pole_floor: the floor prior of poles cut by the image border (``floor_prior``): the
            vector ``m`` with ``height = m . (u, v, focal_px)`` px for a pole standing with its
            bottom at ``(u, v)``, learned from whole poles by ``lfe tune``; a pole cut by the
            border with no row of its width in view takes its width from it (height over
            ``pole_aspect``). ``None`` (the default): the widest visible row. Needs ``focal_px``.
        max_components: at most this many colour blobs (largest first) are examined per frame.
        smoothing: optional Kalman smoothing (off by default).
    """

    image_width: int = IMAGE_WIDTH
    image_height: int = IMAGE_HEIGHT
    ball_hsv: HsvRange = field(default_factory=_default_ball)
    goal_hsv: HsvRange = field(default_factory=_default_goal)
    grid_step: int = 4
    focal_px: float | None = DEFAULT_FOCAL_PX
    min_ball_area: float = 30.0
    min_pole_height: float = 4.0
    min_crossbar_length: float = 12.0
    pole_run_ratio: float = 2.0
    pole_aspect: float = 6.75
    fit_trim_px: float = 3.0
    min_pole_aspect: float = 0.0
    min_crossbar_aspect: float = 0.0
    ball_floor: tuple[float, float, float] | None = None
    ball_floor_spread: float = 0.001
    pole_floor: tuple[float, float, float] | None = None
    max_components: int = 8
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)

    def __post_init__(self) -> None:
        for name in ("image_width", "image_height"):
            value = getattr(self, name)
            if not _is_int(value) or not 16 <= value <= 8192:
                raise ConfigError(f"{name} must be an int in [16, 8192], got {value!r}")
        for name in ("ball_hsv", "goal_hsv"):
            if not isinstance(getattr(self, name), HsvRange):
                raise ConfigError(f"{name} must be an HsvRange, got {getattr(self, name)!r}")
        if not _is_int(self.grid_step) or self.grid_step not in (1, 2, 4, 8):
            raise ConfigError(f"grid_step must be 1, 2, 4 or 8, got {self.grid_step!r}")
        if self.focal_px is not None and (not _is_number(self.focal_px) or self.focal_px <= 0):
            raise ConfigError(f"focal_px must be a positive number or None, got {self.focal_px!r}")
        for name in (
            "min_ball_area",
            "min_pole_height",
            "min_crossbar_length",
            "fit_trim_px",
            "min_pole_aspect",
            "min_crossbar_aspect",
        ):
            value = getattr(self, name)
            if not _is_number(value) or value < 0:
                raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")
        if not _is_number(self.pole_aspect) or self.pole_aspect <= 0:
            raise ConfigError(f"pole_aspect must be a positive number, got {self.pole_aspect!r}")
        if not _is_number(self.pole_run_ratio) or self.pole_run_ratio < 1.0:
            raise ConfigError(f"pole_run_ratio must be a number >= 1, got {self.pole_run_ratio!r}")
        if not _is_int(self.max_components) or not 1 <= self.max_components <= 256:
            raise ConfigError(
                f"max_components must be an int in [1, 256], got {self.max_components!r}"
            )
        for name in ("ball_floor", "pole_floor"):
            self._check_prior(name)
        if not _is_number(self.ball_floor_spread) or self.ball_floor_spread <= 0:
            raise ConfigError(
                f"ball_floor_spread must be a number > 0, got {self.ball_floor_spread!r}"
            )
        if not isinstance(self.smoothing, SmoothingConfig):
            raise ConfigError(f"smoothing must be a SmoothingConfig, got {self.smoothing!r}")

    def _check_prior(self, name: str) -> None:
        """A floor prior: None or 3 finite numbers (stored as a tuple); needs ``focal_px``."""
        prior = getattr(self, name)
        if prior is None:
            return
        if (
            not isinstance(prior, (list, tuple))
            or len(prior) != 3
            or not all(_is_number(x) for x in prior)
        ):
            raise ConfigError(f"{name} must be 3 finite numbers or None, got {prior!r}")
        if self.focal_px is None:
            raise ConfigError(f"{name} needs focal_px (rays from pixels), got focal_px None")
        object.__setattr__(self, name, tuple(float(x) for x in prior))

    # JSON -----------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-friendly dict, with a format tag and version."""
        return {"format": FORMAT, "version": FORMAT_VERSION, **dataclasses.asdict(self)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> PerceptionConfig:
        """Inverse of ``to_dict``; names any unknown key or foreign format."""
        if not isinstance(values, dict):
            raise ConfigError(
                f"a perception config must be a JSON object, got {type(values).__name__}"
            )
        values = {"format": FORMAT, "version": FORMAT_VERSION, **values}  # both optional
        check_header(values, FORMAT, FORMAT_VERSION, what="perception config", error=ConfigError)
        del values["format"], values["version"]
        check_keys(values, (f.name for f in dataclasses.fields(cls)), what="PerceptionConfig")
        nested = {"ball_hsv": HsvRange, "goal_hsv": HsvRange, "smoothing": SmoothingConfig}
        for key, kind in nested.items():
            if key in values:
                sub = values[key]
                if not isinstance(sub, dict):
                    raise ConfigError(f"{key} must be a JSON object, got {sub!r}")
                check_keys(sub, (f.name for f in dataclasses.fields(kind)), what=key)
                values[key] = kind(**sub)
        return cls(**values)

    def to_json(self) -> str:
        """The config as indented JSON text."""
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> PerceptionConfig:
        """Parse JSON text written by ``to_json``."""
        try:
            values = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"perception config is not valid JSON: {exc}") from exc
        return cls.from_dict(values)

    def save(self, path: str | Path) -> Path:
        """Write the config as JSON to ``path`` atomically (parents created); returns the path."""
        return write_text_atomic(path, self.to_json() + "\n")

    @classmethod
    def load(cls, path: str | Path) -> PerceptionConfig:
        """Read a config written by ``save`` (ConfigError naming the file and the field)."""
        values = read_json(path, what="perception config", error=ConfigError)
        try:
            return cls.from_dict(values)
        except (ConfigError, TypeError) as exc:
            raise ConfigError(f"{path}: {exc}") from None

    def replace(self, **changes: Any) -> PerceptionConfig:
        """A copy with ``changes`` applied (validated)."""
        return dataclasses.replace(self, **changes)
