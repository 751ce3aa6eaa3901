"""Defect pool (paint paper, section 3.3): departures of the phase derivative from its
smooth background, in units of the local noise.

A defect is a local, high-frequency departure of the derivative (paper Eq. 4) from the
slowly varying derivative of the part's own shape. The background is a Gaussian-weighted
local linear fit of the derivative over the fringe region (first-order normalised
convolution, so neither the region's boundary nor a linear trend biases it) made robust by
re-fitting it without the strongest departures (so a defect does not raise its own
background). Gently curved areas change the background, not the departure, and do not
trigger.

The departure is measured in noise sigmas. The phase noise of a least-squares fringe fit is
``sigma_phi ~ sigma_I / B``: it grows where the modulation ``B`` is low (white paint, the
rim of the fringe region). The score is therefore ``|D - background| * B / c``, with ``c``
a robust (median absolute deviation) estimate of the noise of ``(D - background) * B`` over
the segment's fringe region, so one threshold in sigmas holds on every colour.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from inspection.paint._validate import check_image, check_same_shape

__all__ = ["derivative_background", "noise_scale", "departure_score"]

_MAD_TO_SIGMA = 1.4826
_MAX_NOISE_SAMPLES = 1 << 16


def _blur(x: np.ndarray, sigma: float) -> np.ndarray:
    return cv2.GaussianBlur(x, (0, 0), sigma, borderType=cv2.BORDER_CONSTANT)


def _moment_kernels(sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """1-D Gaussian ``g(d)`` and its first and second moment kernels ``d g(d)``, ``d^2 g(d)``."""
    r = max(1, int(math.ceil(3.0 * sigma)))
    d = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-0.5 * (d / sigma) ** 2)
    g /= g.sum()
    return g.astype(np.float32), (d * g).astype(np.float32), (d * d * g).astype(np.float32)


def _local_linear_fit(d: np.ndarray, weights: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian-weighted local linear regression of ``d`` (first-order normalised convolution).

    At every pixel p, fits ``a + b (x - x_p) + c (y - y_p)`` to the weighted neighbourhood
    and returns ``a``. Unlike a plain normalised convolution (zeroth order), a linear trend
    of the background is followed without bias up to the fringe-region boundary, where the
    neighbourhood is one-sided. The weighted moments about each pixel are separable
    correlations with the kernels ``g``, ``d g`` and ``d^2 g`` (``cv2.sepFilter2D``; no
    large-coordinate cancellation, so float32 suffices); pixels whose neighbourhood is too
    thin for a slope fall back to the zeroth-order estimate.
    """
    g, g1, g2 = _moment_kernels(sigma)
    wt = weights.astype(np.float32)
    wd = wt * d.astype(np.float32)

    def corr(x: np.ndarray, kx: np.ndarray, ky: np.ndarray) -> np.ndarray:
        return cv2.sepFilter2D(x, cv2.CV_32F, kx, ky, borderType=cv2.BORDER_CONSTANT)

    s0, sx, sy = corr(wt, g, g), corr(wt, g1, g), corr(wt, g, g1)
    sxx, sxy, syy = corr(wt, g2, g), corr(wt, g1, g1), corr(wt, g, g2)
    t0, tx, ty = corr(wd, g, g), corr(wd, g1, g), corr(wd, g, g1)
    # Solve the symmetric 3x3 system [[s0 sx sy] [sx sxx sxy] [sy sxy syy]] [a b c] = [t0 tx ty]
    # for ``a`` by Cramer's rule (vectorised cofactors; np.linalg.solve on (n, 3, 3) is
    # ten times slower here).
    c00 = sxx * syy - sxy * sxy
    c01 = sxy * sy - sx * syy
    c02 = sx * sxy - sxx * sy
    det = s0 * c00 + sx * c01 + sy * c02
    num = t0 * c00 + tx * c01 + ty * c02
    eps = np.float32(1e-9)
    zeroth = t0 / np.maximum(s0, eps)
    # a well-posed slope needs spread in both directions: det relative to s0 * (s0 sigma^2)^2
    ok = (s0 > 1e-3) & (det > 1e-3 * np.maximum(s0, eps) ** 3 * np.float32(sigma**4))
    out = np.where(ok, num / np.where(ok, det, np.float32(1.0)), zeroth)
    return out.astype(np.float32)


def derivative_background(
    derivative: np.ndarray,
    mask: np.ndarray,
    sigma_px: float,
    *,
    iterations: int = 2,
    clip_sigma: float = 2.5,
) -> np.ndarray:
    """Smooth background of the phase derivative inside the fringe region.

    A Gaussian-weighted local linear fit (first-order normalised convolution) over the
    fringe region, re-estimated without the strongest departures.

    Parameters
    ----------
    derivative : ndarray of shape (h, w), float
        Signed phase derivative (rad/px), at any resolution (usually the coarse grid).
    mask : ndarray of shape (h, w), bool
        Fringe region; pixels outside do not contribute.
    sigma_px : float
        Gaussian sigma in pixels of this grid.
    iterations : int
        Robust re-estimations: each one drops pixels departing more than ``clip_sigma``
        robust sigmas from the previous background.
    clip_sigma : float
        Outlier cut of the robust re-estimation.

    Returns
    -------
    ndarray of shape (h, w), float32
        Background (rad/px); outside the region, the extrapolated fit (0 far from it).
    """
    d = check_image(derivative, "derivative").astype(np.float32, copy=False)
    m = check_image(np.asarray(mask), "mask").astype(np.float32)
    check_same_shape([d, m], ["derivative", "mask"])
    weights = m
    bg = np.zeros_like(d)
    for it in range(iterations + 1):
        bg = _local_linear_fit(d, weights, sigma_px)
        if it == iterations:
            break
        resid = np.abs(d - bg)
        inside = resid[m > 0]
        if inside.size == 0:
            break
        sigma = _MAD_TO_SIGMA * float(np.median(inside)) + 1e-12
        weights = m * (resid <= clip_sigma * sigma)
    return bg


def noise_scale(
    derivative: np.ndarray, background: np.ndarray, modulation: np.ndarray, mask: np.ndarray
) -> float:
    """Robust noise constant ``c`` of ``(derivative - background) * modulation``.

    ``c`` is 1.4826 times the median absolute value (the normal-consistent MAD about 0) of
    ``(D - background) * B`` inside ``mask``, taken on an evenly strided subsample of at
    most 65536 pixels (noise is stationary; the median of a subsample is as good and much
    cheaper than the full residual map).

    Parameters
    ----------
    derivative, background : ndarray of shape (h, w), float
        Signed phase derivative and its background (rad/px).
    modulation : ndarray of shape (h, w), float
        ``B`` in grey levels.
    mask : ndarray of shape (h, w), bool
        Fringe region.

    Returns
    -------
    float
        ``c`` in rad/px times grey levels; the noise sigma of the residual at a pixel is
        ``c / B``. ``inf`` when the mask is empty (nothing can be detected).
    """
    check_same_shape(
        [derivative, background, modulation, mask],
        ["derivative", "background", "modulation", "mask"],
    )
    h, w = derivative.shape
    stride = max(1, int(np.ceil(np.sqrt(h * w / _MAX_NOISE_SAMPLES))))
    sub = (slice(None, None, stride), slice(None, None, stride))
    m = np.asarray(mask)[sub].astype(bool)
    if not m.any():
        return float("inf")
    resid = derivative[sub][m].astype(np.float64) - background[sub][m]
    vals = np.abs(resid * modulation[sub][m])
    c = _MAD_TO_SIGMA * float(np.median(vals))
    return c if c > 0 else float("inf")


def departure_score(
    derivative: np.ndarray, background: np.ndarray, modulation: np.ndarray, noise: float
) -> np.ndarray:
    """Departure of the derivative from its background, in noise sigmas.

    ``score = |D - background| * B / c`` (see the module docstring).

    Parameters
    ----------
    derivative, background : ndarray of shape (h, w), float32
        Signed phase derivative and its background (rad/px).
    modulation : ndarray of shape (h, w), float32
        ``B``, grey levels.
    noise : float
        ``c`` from :func:`noise_scale`.

    Returns
    -------
    ndarray of shape (h, w), float32
        Score in sigmas (0 everywhere when ``noise`` is infinite).
    """
    check_same_shape(
        [derivative, background, modulation], ["derivative", "background", "modulation"]
    )
    diff = cv2.absdiff(derivative, background)
    scale = 0.0 if not np.isfinite(noise) else 1.0 / noise
    return cv2.multiply(diff, modulation, scale=scale)
