from dataclasses import replace

import pytest

from lfe_vision.errors import ConfigError
from sim_render import SceneConfig
from sim_render.camera import CameraIntrinsics
from sim_render.scene import load_scene


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("ball_radius", -0.1, "ball_radius must be a positive"),
        ("field_length", 0.0, "field_length must be a positive"),
        ("goal_width", float("nan"), "goal_width must be a positive"),
        ("camera_fovy_deg", 0.5, "camera_fovy_deg must be in"),
        ("camera_fovy_deg", 200.0, "camera_fovy_deg must be in"),
        ("camera_tilt_deg", 95.0, "camera_tilt_deg must be in"),
        ("motor_lag", -0.01, "motor_lag must be a finite number >= 0"),
        ("physics_substeps", 0, "physics_substeps must be a positive int"),
        ("max_steps", 2.5, "max_steps must be a positive int"),
        ("sensor_delay", -1, "sensor_delay must be an int"),
        ("command_drop_prob", 1.0, "command_drop_prob must be in"),
        ("ball_rgb", (1.2, 0.0, 0.0), "ball_rgb must be three floats"),
        ("goal_width", 5.0, "goal_width .* must be smaller than field_width"),
    ],
)
def test_bad_values_are_named(key, value, match):
    with pytest.raises(ConfigError, match=match):
        replace(SceneConfig(), **{key: value})


def test_from_dict_names_unknown_key():
    with pytest.raises(ConfigError, match="unknown SceneConfig key.*'ball_size'"):
        SceneConfig.from_dict({"ball_size": 1.0})


def test_dict_round_trip():
    cfg = replace(SceneConfig(), goal_width=1.2, ball_rgb=(0.9, 0.1, 0.1))
    assert SceneConfig.from_dict(cfg.to_dict()) == cfg


def test_model_follows_config():
    cfg = replace(SceneConfig(), camera_fovy_deg=60.0, control_period=0.04, physics_substeps=10)
    model = load_scene(cfg)
    assert model.opt.timestep == pytest.approx(0.004)
    assert CameraIntrinsics.from_model(model, 512, 480) == CameraIntrinsics.from_config(cfg)
    assert model.camera("onboard").fovy[0] == pytest.approx(60.0)
