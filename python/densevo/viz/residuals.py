"""Residual and robust-weight images of an estimate, for display.

The core does not return its per-pixel residuals (``AlignResult`` holds only statistics), so
they are recomputed here, in numpy, from the two frames and the estimated ``T_cur_ref``, at the
finest level (level 0) and in the reference frame's pixels, following the photometric error of
Kerl, Sturm, Cremers, ICRA 2013:

- a reference pixel ``x`` with depth ``Z`` and intensity gradient ``|grad I_ref| >=
  min_gradient`` (central differences: the tracker's ``selection = "threshold"`` rule; its
  default, ``"adaptive"``, keeps other pixels, so this is a display of similar pixels) is lifted,
  ``P = Z K^-1 [x; 1]``, moved, ``p = T_cur_ref P``, and projected, ``x' = pi(p)``;
- ``r(x) = I_cur(x') - I_ref(x)``, with a bilinear lookup of ``I_cur``;
- the scale ``sigma`` is the Student-t fixed point ``sigma^2 = mean(r^2 (nu + 1) / (nu +
  r^2 / sigma^2))`` (ICRA 2013, eq. 12), and the weight ``w = (nu + 1) / (nu + r^2 /
  sigma^2)`` of the same paper, shown divided by its largest value ``(nu + 1) / nu``.

These are the default weighting of the tracker (``weight = "student_t"``, ``nu = 5``); the
images show which pixels the estimate explains and which it ignored. They are a display: the
tracker's own residuals (on the selected points only, with its scale of the last iteration)
can differ in detail.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

__all__ = ["photometric_residuals", "student_t_scale", "student_t_weights"]


def student_t_scale(r: np.ndarray, nu: float = 5.0, iterations: int = 50) -> float:
    """The Student-t scale of residuals ``r`` (finite values), by the fixed-point iteration of
    ICRA 2013, eq. 12. NaN for no residuals; 0 when all residuals are 0."""
    r = np.asarray(r, dtype=np.float64)
    r = r[np.isfinite(r)]
    if r.size == 0:
        return float("nan")
    r2 = r * r
    var = float(np.mean(r2))
    for _ in range(iterations):
        if var <= 0.0:
            return 0.0
        new = float(np.mean(r2 * (nu + 1.0) / (nu + r2 / var)))
        if abs(new - var) <= 1e-9 * var:
            var = new
            break
        var = new
    return float(np.sqrt(var))


def student_t_weights(r: np.ndarray, sigma: float, nu: float = 5.0) -> np.ndarray:
    """``w = (nu + 1) / (nu + (r / sigma)^2)`` (Kerl et al., ICRA 2013); NaN where ``r`` is NaN."""
    s2 = max(float(sigma) ** 2, 1e-30)
    r = np.asarray(r, dtype=np.float64)
    return (nu + 1.0) / (nu + r * r / s2)


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    u0 = np.floor(u).astype(np.intp)
    v0 = np.floor(v).astype(np.intp)
    au, av = u - u0, v - v0
    return ((img[v0, u0] * (1 - au) + img[v0, u0 + 1] * au) * (1 - av)
            + (img[v0 + 1, u0] * (1 - au) + img[v0 + 1, u0 + 1] * au) * av)


def photometric_residuals(
    ref_intensity: np.ndarray, ref_depth: np.ndarray, cur_intensity: np.ndarray,
    K: np.ndarray, T_cur_ref: np.ndarray, min_gradient: float = 0.025, nu: float = 5.0,
) -> Tuple[np.ndarray, np.ndarray, float]:
    """``(residual, weight, sigma)``: residual and normalised weight images ``(H, W)`` float32
    in the reference's pixels (NaN where no residual: no depth, too little gradient, or
    warped outside the current image) and the Student-t scale. Images are the undistorted
    level-0 images of :class:`densevo.RgbdFrame` (intensity in [0, 1], depth in metres, NaN
    missing)."""
    I_ref = np.asarray(ref_intensity, dtype=np.float64)
    Z = np.asarray(ref_depth, dtype=np.float64)
    I_cur = np.asarray(cur_intensity, dtype=np.float64)
    h, w = I_ref.shape
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    gx = np.zeros_like(I_ref)
    gy = np.zeros_like(I_ref)
    gx[1:-1, 1:-1] = 0.5 * (I_ref[1:-1, 2:] - I_ref[1:-1, :-2])
    gy[1:-1, 1:-1] = 0.5 * (I_ref[2:, 1:-1] - I_ref[:-2, 1:-1])
    selected = np.isfinite(Z) & (Z > 0) & (gx * gx + gy * gy >= min_gradient * min_gradient)
    v, u = np.nonzero(selected)
    z = Z[v, u]
    P = np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z])
    T = np.asarray(T_cur_ref, dtype=np.float64)
    p = T[:3, :3] @ P + T[:3, 3:4]
    front = p[2] > 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        u2 = fx * p[0] / p[2] + cx
        v2 = fy * p[1] / p[2] + cy
    inside = front & (u2 >= 0) & (v2 >= 0) & (u2 < w - 1) & (v2 < h - 1)
    residual = np.full((h, w), np.nan)
    r = _bilinear(I_cur, u2[inside], v2[inside]) - I_ref[v[inside], u[inside]]
    residual[v[inside], u[inside]] = r
    sigma = student_t_scale(r, nu)
    weight = student_t_weights(residual, sigma if np.isfinite(sigma) else 1.0, nu)
    weight *= nu / (nu + 1.0)
    return residual.astype(np.float32), weight.astype(np.float32), sigma
