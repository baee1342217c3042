"""The onboard camera: intrinsics from the model, projection, and exact ground-truth features.

Everything here is plain geometry on the scene's known shapes (a sphere, two vertical cylinders,
a box crossbar), vectorised over a batch of robot poses, so the batched trial runner and
``SoccerSim`` compute the same features. Definitions follow ``lfe_vision.features``; centred
image coordinates ``(u, v)``: u right, v up, origin at the image centre.

Projection (MuJoCo camera frame: x right, y up, looking along -z):
    p_c = R^T (p_w - t),  depth = -p_c[2],  u = f p_c[0] / depth,  v = f p_c[1] / depth,
with ``f = 0.5 H / tan(fovy / 2)`` (api-notes).

Ball: a sphere of radius r centred at C (in the camera frame, forward = +z) projects to the conic
``d^T (C C^T - (|C|^2 - r^2) I) d = 0`` over ray directions ``d = (u/f, v/f, 1)``. Its centre and
semi-axes come from the conic's 2x2 block. ``ball_pos`` is the ellipse centre's u and
``ball_size`` is ``a + b`` (the diameter of the circle with the mean semi-axis), unclipped: the
perception's circle fit to the visible outline estimates the same numbers at the border.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lfe_vision.features import N_FEATURES, Features
from sim_render.config import SceneConfig
from sim_render.gl import mujoco
from sim_render.scene import CAMERA_NAME

#: Minimum visible area of the ball's silhouette (px^2) for it to count as visible.
MIN_BALL_AREA_PX = 30.0
#: Minimum visible height of a pole (px) for it to count as visible.
MIN_POLE_HEIGHT_PX = 4.0
#: Minimum visible width of a pole (px) for it to count as visible: its centreline in the image.
_N_RIM = 24  # points on each pole's top and bottom rim


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the onboard camera in centred pixel coordinates."""

    focal_px: float
    width: int
    height: int
    fovy_deg: float

    @classmethod
    def from_config(cls, config: SceneConfig) -> CameraIntrinsics:
        """Intrinsics implied by the config's fovy and image size (as MuJoCo renders them)."""
        f = 0.5 * config.image_height / math.tan(math.radians(config.camera_fovy_deg) / 2.0)
        return cls(f, config.image_width, config.image_height, config.camera_fovy_deg)

    @classmethod
    def from_model(cls, model: mujoco.MjModel, width: int, height: int) -> CameraIntrinsics:
        """Intrinsics read from the compiled model's onboard camera."""
        cam = model.camera(CAMERA_NAME)
        fovy = float(cam.fovy[0])
        f = 0.5 * height / math.tan(math.radians(fovy) / 2.0)
        return cls(f, width, height, fovy)

    def matrix(self) -> np.ndarray:
        """OpenCV-style 3x3 K for pixel indices (column, row), origin at the top-left pixel."""
        return np.array(
            [
                [self.focal_px, 0.0, self.width / 2 - 0.5],
                [0.0, self.focal_px, self.height / 2 - 0.5],
                [0.0, 0.0, 1.0],
            ]
        )


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class CameraMount:
    """The camera's fixed pose in the robot frame (read from the model)."""

    pos: np.ndarray  # (3,) in the robot body frame
    mat: np.ndarray  # (3, 3) columns = camera x, y, z axes in the robot body frame

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> CameraMount:
        """Read the onboard camera's local pose."""
        cam = model.camera(CAMERA_NAME)
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, cam.quat)
        return cls(np.array(cam.pos, dtype=np.float64), mat.reshape(3, 3))

    def world_pose(self, robot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera position (N, 3) and axes (N, 3, 3) for robot poses (N, 3) = (x, y, yaw)."""
        robot = np.atleast_2d(np.asarray(robot, dtype=np.float64))
        c, s = np.cos(robot[:, 2]), np.sin(robot[:, 2])
        rot = np.zeros((len(robot), 3, 3))
        rot[:, 0, 0], rot[:, 0, 1] = c, -s
        rot[:, 1, 0], rot[:, 1, 1] = s, c
        rot[:, 2, 2] = 1.0
        pos = np.einsum("nij,j->ni", rot, self.pos)
        pos[:, 0] += robot[:, 0]
        pos[:, 1] += robot[:, 1]
        return pos, rot @ self.mat


def to_camera(points: np.ndarray, cam_pos: np.ndarray, cam_mat: np.ndarray) -> np.ndarray:
    """World points (N, ..., 3) into camera coordinates (right, up, forward), (N, ..., 3).

    Points of shape (1, ..., 3) are the same points for every camera (a static object).
    """
    pts = np.asarray(points, dtype=np.float64)
    n = cam_pos.shape[0]
    flat = pts.reshape(pts.shape[0], -1, 3) - cam_pos[:, None, :]
    pc = np.matmul(flat, cam_mat)  # rows (p - t)^T R = (R^T (p - t))^T, MuJoCo axes
    pc[..., 2] *= -1.0  # forward = -z_mujoco
    return pc.reshape((n,) + pts.shape[1:])


def project(
    points: np.ndarray, cam_pos: np.ndarray, cam_mat: np.ndarray, focal_px: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project world points (N, ..., 3) to centred (u, v) and depth (NaN u, v behind the camera)."""
    pc = to_camera(points, cam_pos, cam_mat)
    depth = pc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(depth > 1e-6, focal_px / depth, np.nan)
    return pc[..., 0] * inv, pc[..., 1] * inv, depth


def _inside_fraction(
    centre: np.ndarray, semi: np.ndarray, axes: np.ndarray, width: int, height: int, k: int = 256
) -> np.ndarray:
    """Fraction of each ellipse's area inside the image |u| <= W/2, |v| <= H/2 (batch).

    Integrates the clipped vertical chord over the ellipse's u-range inside the image (midpoint
    rule, ``k`` columns spread over that range only, so a thin sliver is measured as finely as a
    whole ellipse). Ellipse: ``(p - c)^T A (p - c) <= 1`` with ``A = V diag(1/a^2, 1/b^2) V^T``;
    at ``u = c_u + du`` it spans ``dv = (-A12 du +- sqrt(A12^2 du^2 - A22 (A11 du^2 - 1))) / A22``
    and ``|du| <= sqrt(A22 / det A)``.
    """
    inv2 = 1.0 / semi**2  # (N, 2)
    a_mat = np.einsum("nik,nk,njk->nij", axes, inv2, axes)
    a11, a12, a22 = a_mat[:, 0, 0], a_mat[:, 0, 1], a_mat[:, 1, 1]
    det = a11 * a22 - a12 * a12
    half_u = np.sqrt(a22 / det)
    lo = np.maximum(centre[:, 0] - half_u, -width / 2)
    hi = np.minimum(centre[:, 0] + half_u, width / 2)
    span = np.maximum(hi - lo, 0.0)
    t = (np.arange(k) + 0.5) / k
    du = lo[:, None] + span[:, None] * t[None, :] - centre[:, 0:1]
    disc = np.maximum(a12[:, None] ** 2 * du**2 - a22[:, None] * (a11[:, None] * du**2 - 1.0), 0.0)
    root = np.sqrt(disc)
    v_lo = centre[:, 1:2] + (-a12[:, None] * du - root) / a22[:, None]
    v_hi = centre[:, 1:2] + (-a12[:, None] * du + root) / a22[:, None]
    chord = np.maximum(np.minimum(v_hi, height / 2) - np.maximum(v_lo, -height / 2), 0.0)
    inside = chord.sum(axis=1) * span / k
    return np.clip(inside / (math.pi * semi[:, 0] * semi[:, 1]), 0.0, 1.0)


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class BallImage:
    """The ball's exact silhouette: an ellipse (centre, semi-axes, axis directions) per row."""

    u: np.ndarray
    v: np.ndarray
    semi_major: np.ndarray
    semi_minor: np.ndarray
    axes: np.ndarray  # (N, 2, 2): columns = unit directions of the major and minor axes
    visible_area: np.ndarray  # px^2 of the silhouette inside the image
    valid: np.ndarray  # sphere entirely in front of the camera

    @property
    def diameter(self) -> np.ndarray:
        """``a + b``: the feature ``ball_size``."""
        return self.semi_major + self.semi_minor


def ball_image(
    ball_world: np.ndarray,
    cam_pos: np.ndarray,
    cam_mat: np.ndarray,
    radius: float,
    intr: CameraIntrinsics,
) -> BallImage:
    """Exact silhouette ellipse of a sphere for a batch of cameras (see the module docstring)."""
    cen = to_camera(np.asarray(ball_world, dtype=np.float64).reshape(-1, 1, 3), cam_pos, cam_mat)[
        :, 0
    ]
    n = len(cen)
    f = intr.focal_px
    dist2 = np.einsum("ni,ni->n", cen, cen)
    valid = cen[:, 2] > radius * 1.0001
    # M = C C^T - (|C|^2 - r^2) I ; conic over p = (u, v, 1) is S M S with S = diag(1/f, 1/f, 1).
    m = cen[:, :, None] * cen[:, None, :] - (dist2 - radius**2)[:, None, None] * np.eye(3)
    a = m[:, :2, :2] / f**2
    b = m[:, :2, 2] / f
    c0 = m[:, 2, 2]
    u = np.full(n, np.nan)
    v = np.full(n, np.nan)
    sa = np.full(n, np.nan)
    sb = np.full(n, np.nan)
    axes = np.full((n, 2, 2), np.nan)
    area = np.zeros(n)
    if valid.any():
        av, bv, cv = a[valid], b[valid], c0[valid]
        solved = np.linalg.solve(av, bv[:, :, None])[:, :, 0]
        x0 = -solved
        k = np.einsum("ni,ni->n", bv, solved) - cv
        lam, vec = np.linalg.eigh(av)  # ascending; both negative for an ellipse, k negative
        semi = np.sqrt(np.clip(k[:, None] / lam, 0.0, None))  # (N, 2)
        order = np.argsort(-semi, axis=1)
        semi = np.take_along_axis(semi, order, axis=1)
        vec = np.take_along_axis(vec, order[:, None, :], axis=2)
        u[valid], v[valid] = x0[:, 0], x0[:, 1]
        sa[valid], sb[valid] = semi[:, 0], semi[:, 1]
        axes[valid] = vec
        full = math.pi * semi[:, 0] * semi[:, 1]
        frac = np.ones(len(x0))
        # Only ellipses that reach past the border need the sampled inside fraction.
        cut = (np.abs(x0[:, 0]) + semi[:, 0] > intr.width / 2) | (
            np.abs(x0[:, 1]) + semi[:, 0] > intr.height / 2
        )
        if cut.any():
            frac[cut] = _inside_fraction(x0[cut], semi[cut], vec[cut], intr.width, intr.height)
        area[valid] = full * frac
    return BallImage(u, v, sa, sb, axes, area, valid)


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class PoleImage:
    """One pole's visible segment in the image, per row of the batch."""

    u: np.ndarray  # centreline u at the middle of the visible part
    top: np.ndarray  # v of the visible top (clipped to the image)
    bottom: np.ndarray  # v of the visible bottom (clipped)
    top_unclipped: np.ndarray
    bottom_unclipped: np.ndarray
    visible: np.ndarray

    @property
    def height(self) -> np.ndarray:
        """Visible height in px."""
        return self.top - self.bottom


def _rim(center_xy: tuple[float, float], z: float, radius: float) -> np.ndarray:
    ang = np.linspace(0.0, 2 * np.pi, _N_RIM, endpoint=False)
    return np.stack(
        [
            center_xy[0] + radius * np.cos(ang),
            center_xy[1] + radius * np.sin(ang),
            np.full(_N_RIM, z),
        ],
        axis=1,
    )


def pole_points(pole_xy: tuple[float, float], height: float, radius: float) -> np.ndarray:
    """World points describing a pole: top rim, bottom rim, axis top, axis bottom."""
    rims = np.concatenate([_rim(pole_xy, height, radius), _rim(pole_xy, 0.0, radius)])
    axis = np.array([[pole_xy[0], pole_xy[1], height], [pole_xy[0], pole_xy[1], 0.0]])
    return np.concatenate([rims, axis])


def pole_image(
    u: np.ndarray, v: np.ndarray, depth: np.ndarray, intr: CameraIntrinsics
) -> PoleImage:
    """Visible segment of a vertical cylinder standing on the floor (batch of cameras).

    ``u, v, depth`` (N, 2 * _N_RIM + 2) are the projections of ``pole_points``. Top = highest
    image point of the top rim, bottom = lowest image point of the bottom rim (the silhouette's
    extremes); u = the axis' image position at the middle of the visible part.
    """
    front = (depth > 1e-3).all(axis=1)
    # Rows with a point behind the camera are not visible (NaN); others have no NaN.
    top_un = np.where(front, v[:, :_N_RIM].max(axis=1), np.nan)
    bot_un = np.where(front, v[:, _N_RIM : 2 * _N_RIM].min(axis=1), np.nan)
    half_h = intr.height / 2
    top = np.minimum(top_un, half_h)
    bottom = np.maximum(bot_un, -half_h)
    # Centreline: axis from (u_top, v_top) to (u_bot, v_bot); take u at the visible middle.
    ua_t, va_t, ua_b, va_b = u[:, -2], v[:, -2], u[:, -1], v[:, -1]
    mid = 0.5 * (top + bottom)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(np.abs(va_t - va_b) > 1e-9, (mid - va_b) / (va_t - va_b), 0.5)
    uc = ua_b + frac * (ua_t - ua_b)
    with np.errstate(invalid="ignore"):
        visible = front & (top - bottom >= MIN_POLE_HEIGHT_PX) & (np.abs(uc) <= intr.width / 2)
    return PoleImage(uc, top, bottom, top_un, bot_un, visible)


def _crossbar_at_border(
    u_border: np.ndarray,
    config: SceneConfig,
    cam_pos: np.ndarray,
    cam_mat: np.ndarray,
    intr: CameraIntrinsics,
) -> tuple[np.ndarray, np.ndarray]:
    """Visible top and bottom v of the crossbar where it meets the image border column u_border.

    The crossbar's centreline x = goal line, z = goal_height - r is intersected with the column;
    its top and bottom there are taken at z = goal_height and z = goal_height - 2r.
    """
    gx = config.goal_line_x
    hw = 0.5 * config.goal_width
    r = config.goal_pole_radius
    zc = config.goal_height - r
    ends = np.array([[gx, -hw, zc], [gx, hw, zc]])
    pc = to_camera(ends[None], cam_pos, cam_mat)
    f = intr.focal_px
    # u(s) = f (x0 + s dx) / (z0 + s dz) = u_b  ->  s = (u_b z0 - f x0) / (f dx - u_b dz)
    x0, z0 = pc[:, 0, 0], pc[:, 0, 2]
    dx, dz = pc[:, 1, 0] - x0, pc[:, 1, 2] - z0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (u_border * z0 - f * x0) / (f * dx - u_border * dz)
    s = np.clip(s, 0.0, 1.0)
    y = -hw + s * 2 * hw
    top_pts = np.stack([np.full_like(y, gx), y, np.full_like(y, config.goal_height)], axis=1)
    bot_pts = np.stack(
        [np.full_like(y, gx), y, np.full_like(y, config.goal_height - 2 * r)], axis=1
    )
    _, vt, _ = project(top_pts[:, None], cam_pos, cam_mat, f)
    _, vb, _ = project(bot_pts[:, None], cam_pos, cam_mat, f)
    half_h = intr.height / 2
    return np.clip(vt[:, 0], -half_h, half_h), np.clip(vb[:, 0], -half_h, half_h)


#: Minimum visible length (px) of the crossbar for the goal to count as visible on it alone.
MIN_CROSSBAR_LENGTH_PX = 12.0


CROSSBAR_SAMPLES = 33


def crossbar_points(config: SceneConfig, n: int = CROSSBAR_SAMPLES) -> np.ndarray:
    """``2 n`` points along the crossbar's bottom edge, then its top edge, from -y to +y."""
    gx = config.goal_line_x
    hw = 0.5 * config.goal_width
    s = np.linspace(0.0, 1.0, n)
    edges = [config.goal_height - 2 * config.goal_pole_radius, config.goal_height]
    return np.concatenate(
        [
            np.stack([np.full_like(s, gx), -hw + 2 * hw * s, np.full_like(s, z)], axis=1)
            for z in edges
        ]
    )


def crossbar_visible(u: np.ndarray, v: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Whether either edge of the crossbar shows at least MIN_CROSSBAR_LENGTH_PX in the image.

    ``u, v`` (N, 2 K) are the projections of ``crossbar_points`` (bottom edge, top edge).
    """
    with np.errstate(invalid="ignore"):
        inside = (np.abs(u) <= intr.width / 2) & (np.abs(v) <= intr.height / 2)
    # Visible length along u: spread of the inside points (0 when none is inside).
    k = u.shape[1] // 2
    longest = np.zeros(len(u))
    for edge in (slice(0, k), slice(k, 2 * k)):
        ins, ue = inside[:, edge], u[:, edge]
        hi = np.where(ins, ue, -np.inf).max(axis=1)
        lo = np.where(ins, ue, np.inf).min(axis=1)
        longest = np.maximum(longest, np.where(ins.any(axis=1), hi - lo, 0.0))
    return longest >= MIN_CROSSBAR_LENGTH_PX


@dataclass(frozen=True, eq=False)  # holds arrays: identity ==
class GroundTruth:
    """Batch of exact features: vectors (N, 5) NaN where hidden, flags, and the raw geometry."""

    vectors: np.ndarray
    ball_visible: np.ndarray
    goal_visible: np.ndarray
    ball: BallImage
    poles: tuple[PoleImage, PoleImage]  # in world order: +y pole, -y pole

    def features(self, i: int = 0) -> Features:
        """Row ``i`` as a ``Features`` record (sides from the current view only)."""
        return Features.from_vector(self.vectors[i])

    def __len__(self) -> int:
        return len(self.vectors)


class GroundTruthCamera:
    """Computes exact features for robot and ball states of one scene."""

    def __init__(self, config: SceneConfig, model: mujoco.MjModel) -> None:
        self.config = config
        self.intrinsics = CameraIntrinsics.from_model(
            model, config.image_width, config.image_height
        )
        self.mount = CameraMount.from_model(model)
        gx = config.goal_line_x
        pole_y = 0.5 * config.goal_width + config.goal_pole_radius
        self._poles_xy = ((gx, pole_y), (gx, -pole_y))
        self._pole_points = tuple(
            pole_points(xy, config.goal_height, config.goal_pole_radius) for xy in self._poles_xy
        )
        self._goal_points = np.concatenate([*self._pole_points, crossbar_points(config)])

    def camera_pose(self, robot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World camera position and axes for robot poses (N, 3)."""
        return self.mount.world_pose(robot)

    def compute(self, robot: np.ndarray, ball: np.ndarray) -> GroundTruth:
        """Exact features for robot poses (N, 3) = (x, y, yaw) and ball centres (N, 3)."""
        robot = np.atleast_2d(np.asarray(robot, dtype=np.float64))
        ball = np.atleast_2d(np.asarray(ball, dtype=np.float64))
        cam_pos, cam_mat = self.camera_pose(robot)
        intr = self.intrinsics
        cfg = self.config
        n = len(robot)
        bi = ball_image(ball, cam_pos, cam_mat, cfg.ball_radius, intr)
        ball_vis = bi.valid & (bi.visible_area >= MIN_BALL_AREA_PX)
        # Project every static point of the goal in one go: pole +y, pole -y, crossbar.
        u, v, depth = project(self._goal_points[None], cam_pos, cam_mat, intr.focal_px)
        k = len(self._pole_points[0])
        poles = tuple(
            pole_image(
                u[:, i * k : (i + 1) * k],
                v[:, i * k : (i + 1) * k],
                depth[:, i * k : (i + 1) * k],
                intr,
            )
            for i in range(2)
        )
        vec = np.full((n, N_FEATURES), np.nan)
        vec[ball_vis, 0] = bi.diameter[ball_vis]
        vec[ball_vis, 1] = bi.u[ball_vis]
        # Goal: order the two poles by image u (left = smaller u); a pole outside the image is
        # replaced by the crossbar's visible end at the border on its side.
        pa, pb = poles
        bar_vis = crossbar_visible(u[:, 2 * k :], v[:, 2 * k :], intr)
        goal_vis = pa.visible | pb.visible | bar_vis
        half_w = intr.width / 2
        u_p = np.stack([pa.u, pb.u], axis=1)
        h_p = np.stack([pa.height, pb.height], axis=1)
        vis_p = np.stack([pa.visible, pb.visible], axis=1)
        # A hidden pole's stand-in sits on the border where the crossbar leaves the image towards
        # that pole: the side of the crossbar's last point in front of the camera on that end.
        # The crossbar's bottom edge, from the -y end to the +y end.
        ub, db = u[:, 2 * k : 2 * k + CROSSBAR_SAMPLES], depth[:, 2 * k : 2 * k + CROSSBAR_SAMPLES]
        front_bar = db > 1e-3
        nb = ub.shape[1]
        last_plus = np.where(front_bar.any(axis=1), nb - 1 - front_bar[:, ::-1].argmax(axis=1), 0)
        first_minus = np.where(front_bar.any(axis=1), front_bar.argmax(axis=1), 0)
        rows = np.arange(n)
        end_u = (ub[rows, last_plus], ub[rows, first_minus])  # pole +y (k=0), pole -y (k=1)
        for j in range(2):
            need = goal_vis & ~vis_p[:, j]
            if not need.any():
                continue
            side = np.sign(np.nan_to_num(end_u[j], nan=0.0))
            side = np.where(side == 0, 1.0, side)
            u_b = side[need] * half_w
            vt, vb = _crossbar_at_border(u_b, cfg, cam_pos[need], cam_mat[need], intr)
            u_p[need, j] = u_b
            h_p[need, j] = np.maximum(vt - vb, 0.0)
        left_first = u_p[:, 0] <= u_p[:, 1]
        h_left = np.where(left_first, h_p[:, 0], h_p[:, 1])
        h_right = np.where(left_first, h_p[:, 1], h_p[:, 0])
        size = 0.5 * (h_left + h_right)
        with np.errstate(invalid="ignore", divide="ignore"):
            orient = np.clip((h_left - h_right) / size, -1.0, 1.0)
        pos = 0.5 * (u_p[:, 0] + u_p[:, 1])
        # A stand-in that cannot be measured (crossbar end behind the camera, zero size) leaves
        # the goal unmeasurable: it then counts as not visible.
        goal_vis &= np.isfinite(size) & np.isfinite(pos) & np.isfinite(orient) & (size > 0)
        vec[goal_vis, 2] = size[goal_vis]
        vec[goal_vis, 3] = pos[goal_vis]
        vec[goal_vis, 4] = orient[goal_vis]
        return GroundTruth(vec, ball_vis, goal_vis, bi, poles)  # type: ignore[arg-type]
