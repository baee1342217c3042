"""A noise model of perception for the fast runners: ground-truth features made to look perceived.

``FeatureNoise`` adds, per feature (x1..x5), a bias and Gaussian noise, and hides a truly
visible ball or goal with a miss probability (perception did not find it). ``fit`` estimates
all three from perceived and true vectors of the same frames; ``from_dataset`` measures them
by running ``Perception`` on a dataset's frames against the dataset's ground truth (e.g. the
committed reference datasets), so a fast build or evaluation sees errors like the rendered
pipeline's without rendering.

The fit is robust: sigma is 1.4826 x the median absolute deviation of the errors and the bias
their median, so the rare gross error (a ball half hidden by the goal post) does not inflate
the noise of every frame. Those gross errors are reported (``fit_report["gross"]``: the share
of errors beyond 5 sigma; ``fit_report["p95"]``), not modelled.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lfe_vision.errors import ConfigError
from lfe_vision.features import BALL_SLICE, FEATURE_NAMES, GOAL_SLICE, N_FEATURES

_ZERO5 = (0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class FeatureNoise:
    """Perception-like noise on ground-truth features (see the module docstring).

    Attributes:
        sigma: Gaussian standard deviation per feature.
        bias: mean error per feature (perceived minus true).
        miss_ball: probability that a visible ball is reported not visible, per period.
        miss_goal: the same for the goal.
        fit_report: what ``fit`` measured (empty for a hand-made model).
    """

    sigma: tuple[float, float, float, float, float] = _ZERO5
    bias: tuple[float, float, float, float, float] = _ZERO5
    miss_ball: float = 0.0
    miss_goal: float = 0.0
    fit_report: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        for name in ("sigma", "bias"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (N_FEATURES,) or not np.isfinite(v).all():
                raise ConfigError(f"FeatureNoise.{name} must be {N_FEATURES} finite numbers")
        if (np.asarray(self.sigma) < 0).any():
            raise ConfigError(f"FeatureNoise.sigma must be >= 0, got {self.sigma!r}")
        for name in ("miss_ball", "miss_goal"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"FeatureNoise.{name} must be in [0, 1], got {v!r}")

    @property
    def is_zero(self) -> bool:
        """True when ``apply`` returns its input unchanged."""
        return not (any(self.sigma) or any(self.bias) or self.miss_ball or self.miss_goal)

    def apply(self, vectors: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Vectors (n, 5) with bias, noise and misses (NaN stays NaN; input unchanged)."""
        if self.is_zero:
            return vectors
        out = vectors + np.asarray(self.bias)
        if any(self.sigma):
            out = out + rng.standard_normal(vectors.shape) * np.asarray(self.sigma)
        for p, cols in ((self.miss_ball, BALL_SLICE), (self.miss_goal, GOAL_SLICE)):
            if p:
                out[rng.random(len(out)) < p, cols] = np.nan
        return out

    @classmethod
    def estimate(cls, perceived: np.ndarray, truth: np.ndarray) -> FeatureNoise:
        """Estimate the model from perceived and true vectors (N, 5) of the same frames."""
        p = np.asarray(perceived, dtype=np.float64).reshape(-1, N_FEATURES)
        t = np.asarray(truth, dtype=np.float64).reshape(-1, N_FEATURES)
        if p.shape != t.shape or not len(p):
            raise ConfigError(
                f"perceived {p.shape} and truth {t.shape} must be the same, non-empty shape"
            )
        sigma, bias = [], []
        report: dict[str, Any] = {"frames": len(p), "n": [], "p95": [], "gross": []}
        for k in range(N_FEATURES):
            both = np.isfinite(p[:, k]) & np.isfinite(t[:, k])
            err = p[both, k] - t[both, k]
            med = float(np.median(err)) if len(err) else 0.0
            mad = float(np.median(np.abs(err - med))) if len(err) else 0.0
            sigma.append(1.4826 * mad)
            bias.append(med)
            report["n"].append(int(len(err)))
            report["p95"].append(float(np.percentile(np.abs(err), 95)) if len(err) else 0.0)
            far = np.abs(err - med) > 5 * 1.4826 * mad if mad > 0 else err != med
            report["gross"].append(float(far.mean()) if len(err) else 0.0)
        misses = {}
        for name, cols in (("ball", BALL_SLICE), ("goal", GOAL_SLICE)):
            seen = np.isfinite(t[:, cols]).all(axis=1)
            found = np.isfinite(p[:, cols]).all(axis=1)
            misses[name] = float((seen & ~found).sum() / max(seen.sum(), 1))
            report[f"false_{name}"] = float((~seen & found).sum() / max((~seen).sum(), 1))
        report["features"] = list(FEATURE_NAMES)
        return cls(tuple(sigma), tuple(bias), misses["ball"], misses["goal"], fit_report=report)

    @classmethod
    def from_dataset(
        cls, path: str | Path, *, frames: int | None = 400, perception: Any = None
    ) -> FeatureNoise:
        """Measure the model on a dataset: ``perception`` on its frames against its truth.

        ``frames`` frames spread over the dataset (all when None); ``perception`` defaults to
        ``Perception()``.
        """
        from lfe_vision.dataset import Dataset, load_arrays
        from lfe_vision.perception import Perception

        fs = load_arrays(Dataset.open(path), frames=frames)
        perception = perception or Perception()
        perceived = np.stack([perception.extract(f).vector() for f in fs.frames])
        noise = cls.estimate(perceived, fs.truth)
        noise.fit_report["dataset"] = str(path)
        return noise

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly fields (the fit report included)."""
        return {
            "sigma": list(self.sigma),
            "bias": list(self.bias),
            "miss_ball": self.miss_ball,
            "miss_goal": self.miss_goal,
            "fit_report": self.fit_report,
        }
