"""Optional temporal smoothing of the feature vector: constant-velocity Kalman filters.

Two independent filters (filterpy ``KalmanFilter``), one for the ball (x1, x2) and one for the
goal (x3, x4, x5 with x5 scaled by ``orient_scale`` so all measured values are in px), because
the two objects appear and disappear independently. For ``nz`` measured values the state is
``[p, v]`` (``2 nz``) and, with one frame as the time step ``dt = 1``::

    F = [[I, dt I], [0, I]]        x' = F x           (constant velocity)
    H = [I, 0]                     z  = H x + noise   (positions measured)
    Q = Q_discrete_white_noise(dim=2, dt, var=process_var, block_size=nz, order_by_dim=False)
    R = measurement_var I

Per object and frame: a detection of a lost object initialises the filter (``x = [z, 0]``); a
detection of a tracked one runs predict + update, unless its normalised innovation squared
``y^T S^-1 y`` (``y = z - H x``, ``S = H P H^T + R``) exceeds ``reset_gate``, which re-initialises
it (a jump, e.g. a pole leaving the image); a missed detection runs a predict-only step and
reports the prediction as visible for at most ``max_missed`` frames, after which the object is
lost (NaN). Filterpy pitfall (api-notes): measurements are passed as (nz, 1) columns with
``kf.H`` set, never as 1-D vectors with ``H=``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from lfe_vision.features import BALL_SLICE, GOAL_SLICE, N_FEATURES, Features
from lfe_vision.perception.config import SmoothingConfig


class _Track:
    """A constant-velocity Kalman track of ``nz`` values with coasting and re-initialisation."""

    def __init__(self, nz: int, config: SmoothingConfig, dt: float = 1.0) -> None:
        # imported here: filterpy loads scipy.stats (most of a second), and a pipeline runs
        # without smoothing unless its config asks for it
        from filterpy.common import Q_discrete_white_noise
        from filterpy.kalman import KalmanFilter

        self.nz = nz
        self.config = config
        kf = KalmanFilter(dim_x=2 * nz, dim_z=nz)
        eye = np.eye(nz)
        kf.F = np.block([[eye, dt * eye], [np.zeros((nz, nz)), eye]])
        kf.H = np.hstack([eye, np.zeros((nz, nz))])
        kf.Q = Q_discrete_white_noise(
            dim=2, dt=dt, var=config.process_var, block_size=nz, order_by_dim=False
        )
        kf.R = config.measurement_var * eye
        self.kf = kf
        self.missed = 0
        self.active = False

    def _init(self, z: np.ndarray) -> None:
        kf, nz = self.kf, self.nz
        kf.x = np.vstack([z, np.zeros((nz, 1))])
        # Position as uncertain as a measurement; velocity unknown (a few px per frame).
        kf.P = np.diag(np.r_[np.full(nz, self.config.measurement_var), np.full(nz, 100.0)])
        self.active = True
        self.missed = 0

    def report(self) -> np.ndarray:
        """The position estimate, extrapolated ``lead_frames`` ahead: ``p + lead v``."""
        nz, lead = self.nz, self.config.lead_frames
        return self.kf.x[:nz, 0] + lead * self.kf.x[nz:, 0]

    def step(self, z: np.ndarray | None) -> np.ndarray | None:
        """One frame: ``z`` (nz,) measured values or None; returns the estimate or None (lost)."""
        if z is not None:
            zc = np.asarray(z, dtype=np.float64).reshape(self.nz, 1)
            if not self.active:
                self._init(zc)
            else:
                kf = self.kf
                kf.predict()
                y = zc - kf.H @ kf.x
                s = kf.H @ kf.P @ kf.H.T + kf.R
                nis = float((y.T @ np.linalg.solve(s, y))[0, 0])  # normalised innovation squared
                gate = self.config.reset_gate
                if gate is not None and nis > gate:
                    self._init(zc)
                else:
                    kf.update(zc)
                self.missed = 0
            return self.report()
        if not self.active or self.missed >= self.config.max_missed:
            self.active = False
            return None
        self.kf.predict()
        self.kf.update(None)  # predict-only step: posterior = prior
        self.missed += 1
        return self.report()

    def reset(self) -> None:
        """Forget the track."""
        self.active = False
        self.missed = 0


class FeatureSmoother:
    """Kalman smoothing of a stream of ``Features`` (see the module docstring).

    Example::

        smoother = FeatureSmoother(SmoothingConfig(enabled=True))
        smoothed = [smoother.update(f) for f in features]
    """

    def __init__(self, config: SmoothingConfig | None = None) -> None:
        self.config = config or SmoothingConfig(enabled=True)
        self._ball = _Track(2, self.config)
        self._goal = _Track(3, self.config)

    def reset(self) -> None:
        """Start a new sequence."""
        self._ball.reset()
        self._goal.reset()

    def update(self, features: Features) -> Features:
        """Smooth one frame's features; sides are left to ``SideTracker``."""
        x = features.vector()
        scale = np.array([1.0, 1.0, self.config.orient_scale])
        ball = self._ball.step(x[BALL_SLICE] if features.ball_visible else None)
        goal = self._goal.step(x[GOAL_SLICE] * scale if features.goal_visible else None)
        out = np.full(N_FEATURES, np.nan)
        if ball is not None:
            out[BALL_SLICE] = [max(ball[0], 0.0), ball[1]]
        if goal is not None:
            g = goal / scale
            out[GOAL_SLICE] = [max(g[0], 0.0), g[1], float(np.clip(g[2], -1.0, 1.0))]
        smoothed = Features.from_vector(out)
        return replace(
            smoothed,
            ball_side=features.ball_side if ball is None else smoothed.ball_side,
            goal_side=features.goal_side if goal is None else smoothed.goal_side,
        )


__all__ = ["FeatureSmoother"]
