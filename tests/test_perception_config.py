import dataclasses
import json

import pytest

from lfe_vision.errors import ConfigError
from lfe_vision.perception.config import (
    DEFAULT_FOCAL_PX,
    HsvRange,
    PerceptionConfig,
    SmoothingConfig,
)


def test_defaults_are_valid_and_match_the_scene_camera():
    from sim_render import SceneConfig
    from sim_render.camera import CameraIntrinsics

    cfg = PerceptionConfig()
    assert (cfg.image_height, cfg.image_width) == (480, 512)
    # The default focal length is the simulator camera's (independent computation there).
    assert cfg.focal_px == pytest.approx(CameraIntrinsics.from_config(SceneConfig()).focal_px)
    assert DEFAULT_FOCAL_PX == pytest.approx(342.76, abs=0.01)
    assert not cfg.smoothing.enabled


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"image_width": 8}, "image_width must be an int in"),
        ({"image_height": 480.0}, "image_height must be an int in"),
        ({"grid_step": 3}, "grid_step must be 1, 2, 4 or 8"),
        ({"focal_px": -1.0}, "focal_px must be a positive number or None"),
        ({"focal_px": float("nan")}, "focal_px must be a positive number or None"),
        ({"min_ball_area": -1.0}, "min_ball_area must be a finite number >= 0"),
        ({"min_pole_height": float("inf")}, "min_pole_height must be a finite number >= 0"),
        ({"pole_run_ratio": 0.5}, "pole_run_ratio must be a number >= 1"),
        ({"pole_aspect": 0.0}, "pole_aspect must be a positive number"),
        ({"max_components": 0}, "max_components must be an int in"),
        ({"ball_hsv": (0, 10)}, "ball_hsv must be an HsvRange"),
        ({"smoothing": {"enabled": True}}, "smoothing must be a SmoothingConfig"),
    ],
)
def test_bad_values_are_named(changes, match):
    with pytest.raises(ConfigError, match=match):
        dataclasses.replace(PerceptionConfig(), **changes)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"h_lo": 180, "h_hi": 10}, r"HsvRange.h_lo must be an int in \[0, 179\], got 180"),
        ({"h_lo": 0, "h_hi": 10.5}, r"HsvRange.h_hi must be an int"),
        ({"h_lo": 0, "h_hi": 10, "s_min": 300}, r"HsvRange.s_min must be an int in \[0, 255\]"),
        ({"h_lo": 0, "h_hi": 10, "s_min": 200, "s_max": 100}, "s_min .* must be <= s_max"),
        ({"h_lo": 0, "h_hi": 10, "v_min": 90, "v_max": 80}, "v_min .* must be <= v_max"),
    ],
)
def test_bad_hsv_ranges_are_named(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        HsvRange(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"process_var": 0.0}, "smoothing.process_var must be a positive"),
        ({"measurement_var": -1.0}, "smoothing.measurement_var must be a positive"),
        ({"max_missed": -1}, r"smoothing.max_missed must be an int in \[0, 1000\]"),
        ({"reset_gate": 0.0}, "smoothing.reset_gate must be a positive number or None"),
        ({"enabled": 1}, "smoothing.enabled must be a bool"),
    ],
)
def test_bad_smoothing_values_are_named(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        SmoothingConfig(**kwargs)


def test_hue_ranges_wrap_through_zero():
    red = HsvRange(170, 10, 100, 255, 30, 255)
    assert red.wraps
    assert red.bounds() == [((170, 100, 30), (179, 255, 255)), ((0, 100, 30), (10, 255, 255))]
    blue = HsvRange(100, 130)
    assert not blue.wraps and len(blue.bounds()) == 1


def test_json_round_trip_is_exact(tmp_path):
    cfg = PerceptionConfig(
        ball_hsv=HsvRange(175, 8, 130, 250, 40, 255),
        focal_px=None,
        grid_step=2,
        smoothing=SmoothingConfig(enabled=True, max_missed=3, reset_gate=None),
    )
    assert PerceptionConfig.from_json(cfg.to_json()) == cfg
    path = cfg.save(tmp_path / "sub" / "p.json")
    assert PerceptionConfig.load(path) == cfg
    assert json.loads(path.read_text())["format"] == "lfe-perception-config"


def test_unknown_keys_are_named():
    d = PerceptionConfig().to_dict()
    d["colour"] = 1
    with pytest.raises(ConfigError, match=r"unknown PerceptionConfig key\(s\) \['colour'\]"):
        PerceptionConfig.from_dict(d)


def test_unknown_nested_keys_are_named():
    d = PerceptionConfig().to_dict()
    d["ball_hsv"]["hue"] = 3
    with pytest.raises(ConfigError, match=r"unknown ball_hsv key\(s\) \['hue'\]"):
        PerceptionConfig.from_dict(d)


def test_foreign_format_is_named():
    d = PerceptionConfig().to_dict()
    d["version"] = 99
    with pytest.raises(ConfigError, match="perception config format version 99 is not supported"):
        PerceptionConfig.from_dict(d)


def test_bad_json_text_is_named():
    with pytest.raises(ConfigError, match="perception config is not valid JSON"):
        PerceptionConfig.from_json("{nope")


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="missing.json: no such file"):
        PerceptionConfig.load(tmp_path / "missing.json")
