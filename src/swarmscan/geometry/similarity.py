"""Similarity transforms: the transform itself, and its least-squares fit between point sets."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Sim3:
    """``x_dst = scale * R @ x_src + t``."""

    scale: float
    """Scale factor."""
    R: np.ndarray
    """(3, 3) rotation."""
    t: np.ndarray
    """(3,) translation, metres."""

    @staticmethod
    def identity() -> Sim3:
        return Sim3(1.0, np.eye(3), np.zeros(3))

    @staticmethod
    def from_dict(d: dict) -> Sim3:
        return Sim3(float(d["scale"]), np.asarray(d["R"], float), np.asarray(d["t"], float))

    def to_dict(self) -> dict:
        return {"scale": float(self.scale), "R": np.asarray(self.R).tolist(), "t": np.asarray(self.t).tolist()}

    def apply(self, pts: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(pts, float) @ self.R.T + self.t

    def after(self, first: Sim3) -> Sim3:
        """The transform that applies ``first``, then this one."""
        return Sim3(self.scale * first.scale, self.R @ first.R, self.scale * self.R @ first.t + self.t)

    def rotation_deg(self) -> float:
        return float(np.degrees(np.arccos(np.clip((np.trace(self.R) - 1.0) / 2.0, -1.0, 1.0))))


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True,
            weights: np.ndarray | None = None) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares (s, R, t) with ``dst ~ s R src + t`` for point sets (N, 3) (Umeyama 1991).

    ``weights`` (N,) >= 0 weight each pair's squared residual (e.g. 1/sigma^2 of a prior), so that the
    well-known points decide the transform and the uncertain ones only take part in it.
    """
    src = np.asarray(src, float)
    dst = np.asarray(dst, float)
    if len(src) < 3:
        raise ValueError("alignment needs at least 3 point pairs")
    w = np.ones(len(src)) if weights is None else np.asarray(weights, float)
    if w.shape != (len(src),) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights must be (N,) non-negative with a positive sum")
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    xs, xd = src - mu_s, dst - mu_d
    cov = (xd * w[:, None]).T @ xs
    U, S, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1
    R = U @ D @ Vt
    var_s = float(w @ (xs ** 2).sum(1))
    s = float(np.trace(np.diag(S) @ D) / var_s) if with_scale and var_s > 0 else 1.0
    t = mu_d - s * R @ mu_s
    return s, R, t
