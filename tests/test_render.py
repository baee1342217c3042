"""Rendered frames against exact geometry: the ground truth must agree with segmentation."""

import numpy as np
import pytest

from sim_render import PlacementSampler, SoccerSim
from sim_render.render import SEG_BALL, SEG_CROSSBAR, SEG_POLE_LEFT, SEG_POLE_RIGHT

H, W = 480, 512


def pixel_uv(rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centred image coordinates of pixel centres (u right, v up)."""
    return cols + 0.5 - W / 2, H / 2 - (rows + 0.5)


def touches_border(rows: np.ndarray, cols: np.ndarray) -> bool:
    return rows.min() == 0 or cols.min() == 0 or rows.max() == H - 1 or cols.max() == W - 1


@pytest.fixture(scope="module")
def views(sim: SoccerSim, renderer):
    """Segmentation and ground truth for 60 visible and 60 anywhere placements."""
    places = PlacementSampler(sim.config, "visible").sample(60, seed=11)
    places += PlacementSampler(sim.config, "anywhere").sample(60, seed=11)
    out = []
    for p in places:
        sim.reset(p)
        out.append((renderer.segmentation(sim.data), sim.camera.compute(sim.robot, sim.ball)))
    return out


def test_frame_shape_dtype_and_determinism(sim, renderer):
    sim.reset(seed=3)
    a = renderer.render(sim.data)
    sim.reset(seed=3)
    b = renderer.render(sim.data)
    assert a.shape == (480, 512, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    sim.reset(seed=4)
    assert not np.array_equal(a, renderer.render(sim.data))


def test_colours_only_on_their_objects(sim, renderer):
    sim.reset(seed=5)
    frame = renderer.render(sim.data).astype(int)
    seg = renderer.segmentation(sim.data)
    red = (frame[..., 0] > 1.6 * frame[..., 1] + 20) & (frame[..., 0] > 1.6 * frame[..., 2] + 20)
    blue = (frame[..., 2] > 1.6 * frame[..., 0] + 20) & (frame[..., 2] > 1.3 * frame[..., 1] + 20)
    assert red.sum() > 100 and blue.sum() > 50
    assert (seg[red] == SEG_BALL).mean() > 0.99
    assert np.isin(seg[blue], [SEG_POLE_LEFT, SEG_POLE_RIGHT, SEG_CROSSBAR]).mean() > 0.99


def test_ball_silhouette_matches_segmentation(views):
    checked = 0
    for seg, gt in views:
        ball = seg == SEG_BALL
        rows, cols = np.nonzero(ball)
        if len(rows) < 50 or touches_border(rows, cols):
            continue
        goal_near = np.isin(
            seg[max(rows.min() - 2, 0) : rows.max() + 3, max(cols.min() - 2, 0) : cols.max() + 3],
            [SEG_POLE_LEFT, SEG_POLE_RIGHT, SEG_CROSSBAR],
        )
        if goal_near.any():
            continue
        u, v = pixel_uv(rows, cols)
        # An ellipse's pixel covariance has eigenvalues a^2 / 4 and b^2 / 4.
        semi = 2.0 * np.sqrt(np.linalg.eigvalsh(np.cov(np.stack([u, v]))))
        assert u.mean() == pytest.approx(gt.ball.u[0], abs=1.0)
        assert v.mean() == pytest.approx(gt.ball.v[0], abs=1.0)
        assert semi.sum() == pytest.approx(gt.ball.diameter[0], abs=1.0)
        checked += 1
    assert checked >= 50


def test_pole_ends_match_segmentation(views):
    checked = 0
    for seg, gt in views:
        ball = seg == SEG_BALL
        for label, pole in ((SEG_POLE_LEFT, gt.poles[0]), (SEG_POLE_RIGHT, gt.poles[1])):
            rows, cols = np.nonzero(seg == label)
            if len(rows) < 20 or touches_border(rows, cols):
                continue
            if ball[:, max(cols.min() - 3, 0) : cols.max() + 4].any():  # possibly occluded
                continue
            top = H / 2 - rows.min()  # top edge of the topmost pixel row
            bottom = H / 2 - (rows.max() + 1)
            assert top == pytest.approx(pole.top_unclipped[0], abs=1.0)
            assert bottom == pytest.approx(pole.bottom_unclipped[0], abs=1.0)
            assert pixel_uv(rows, cols)[0].mean() == pytest.approx(pole.u[0], abs=1.5)
            checked += 1
    assert checked >= 50


def test_visibility_flags_match_segmentation(views):
    from sim_render.camera import MIN_BALL_AREA_PX

    for seg, gt in views:
        ball_px = (seg == SEG_BALL).sum()
        goal_px = np.isin(seg, [SEG_POLE_LEFT, SEG_POLE_RIGHT, SEG_CROSSBAR]).sum()
        if abs(ball_px - MIN_BALL_AREA_PX) > 10:  # away from the threshold itself
            assert bool(gt.ball_visible[0]) == (ball_px > MIN_BALL_AREA_PX)
        if gt.goal_visible[0]:
            assert goal_px > 20
        else:
            assert goal_px < 30
    flags = np.array([[g.ball_visible[0], g.goal_visible[0]] for _, g in views])
    assert flags.all(axis=1)[:60].all()  # every "visible" placement has both in view
    assert not flags.all()  # and "anywhere" has some without


def test_overview_camera_shows_the_robot(sim, renderer):
    sim.reset(seed=1)
    frame = renderer.overview(sim.data)
    assert frame.shape == (480, 512, 3) and frame.std() > 10


def test_missing_gl_backend_gives_a_clear_error(tmp_path):
    import subprocess
    import sys

    code = (
        "from sim_render import SoccerSim\n"
        "from sim_render.render import Renderer\n"
        "s = SoccerSim()\n"
        "Renderer(s.model, s.config)\n"
    )
    env = {"MUJOCO_GL": "osmesa", "PATH": "/usr/bin:/bin"}
    res = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert res.returncode != 0
    assert "libegl1" in res.stderr or "PyOpenGL" in res.stderr or "osmesa" in res.stderr.lower()


def test_border_stand_in_matches_crossbar_at_border(sim, renderer):
    """Where a pole is out of view, its stand-in is the crossbar's extent at the border column."""
    from sim_render.camera import _crossbar_at_border

    places = PlacementSampler(sim.config, "anywhere").sample(150, seed=5)
    places += PlacementSampler(sim.config, "visible", difficulty=(0.0, 0.3)).sample(60, seed=5)
    errors = []
    for p in places:
        sim.reset(p)
        gt = sim.camera.compute(sim.robot, sim.ball)
        if not gt.goal_visible[0] or all(pole.visible[0] for pole in gt.poles):
            continue
        seg = renderer.segmentation(sim.data)
        cam_pos, cam_mat = sim.camera.camera_pose(sim.robot)
        for col, u_border in ((0, -W / 2), (W - 1, W / 2)):
            rows = np.nonzero(seg[:, col] == SEG_CROSSBAR)[0]
            if len(rows):
                top, bottom = _crossbar_at_border(
                    np.array([u_border]), sim.config, cam_pos, cam_mat, sim.camera.intrinsics
                )
                errors.append(abs((top - bottom)[0] - len(rows)))
    assert len(errors) >= 40
    assert np.median(errors) <= 1.0 and np.percentile(errors, 90) <= 3.0


@pytest.mark.parametrize(
    "placement",
    [
        (0.0, 0.0, 0.0, 0.232, 0.0),  # ball touching the robot's front
        (0.0, 0.0, 0.4, 0.16, 0.17),  # ball close beside the front corner
        (1.78, -0.24, 0.3, 1.0, 1.0),  # crossbar 0.2 m ahead, just above the camera
    ],
)
def test_close_objects_are_not_clipped(sim, renderer, placement):
    """Geometry that is in view must be rendered even a few centimetres from the camera."""
    from sim_render import Placement

    sim.reset(Placement(*placement))
    gt = sim.camera.compute(sim.robot, sim.ball)
    seg = renderer.segmentation(sim.data)
    if gt.ball_visible[0]:
        assert (seg == SEG_BALL).sum() >= 0.9 * gt.ball.visible_area[0]
    if gt.goal_visible[0]:
        assert np.isin(seg, [SEG_POLE_LEFT, SEG_POLE_RIGHT, SEG_CROSSBAR]).sum() > 500
    assert gt.ball_visible[0] or gt.goal_visible[0]
