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

That residual is not white: its spectrum falls by two to four orders of magnitude from
the lowest spatial frequencies to the Nyquist limit (measured on the tuning parts), as the
orange peel's own curvature and what the background leaves of the part's shape dominate
it. ``c`` is therefore set by the texture, and a sharp small defect (dirt, spits, 2-4 px
at 0.22 mm/px), whose energy sits at the high frequencies, scores only a few of those
sigmas. :func:`whitened_departure_score` measures departures against the high-frequency
noise alone (a prewhitening high-pass, then the local energy of the result).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from inspection.paint._validate import check_axis, check_image, check_same_shape

__all__ = [
    "derivative_background",
    "noise_scale",
    "departure_score",
    "whitened_departure_score",
    "bump_curvature_score",
]

_MAD_TO_SIGMA = 1.4826
_MAX_NOISE_SAMPLES = 1 << 16
_TIER_SAMPLES = 1 << 14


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


def _gaussian(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur with a 3-sigma kernel (zero outside the image)."""
    size = 2 * int(math.ceil(3.0 * sigma)) + 1
    return cv2.GaussianBlur(x, (size, size), sigma, borderType=cv2.BORDER_CONSTANT)


def _gaussian_peak_weight(sigma: float) -> float:
    """Centre weight of the 2-D kernel :func:`_gaussian` uses for ``sigma``."""
    k1 = cv2.getGaussianKernel(2 * int(math.ceil(3.0 * sigma)) + 1, sigma, cv2.CV_64F)
    return float(k1.max()) ** 2


def _subsample_median(x: np.ndarray, m: np.ndarray, samples: int) -> float | None:
    """Median of ``x`` over ``m`` on an evenly strided subsample of about ``samples``
    pixels (``None`` when ``m`` is empty there)."""
    h, w = x.shape
    stride = max(1, int(np.ceil(np.sqrt(h * w / samples))))
    sub_m = m[::stride, ::stride]
    if not sub_m.any():
        return None
    return float(np.median(x[::stride, ::stride][sub_m]))


def _masked_residual(
    derivative: np.ndarray, background: np.ndarray, modulation: np.ndarray, mask: np.ndarray
) -> np.ndarray:
    """``(D - background) * B`` inside ``mask`` (float32 0/1), 0 outside (float32)."""
    d = np.asarray(derivative, np.float32)
    r = cv2.multiply(cv2.subtract(d, np.asarray(background, np.float32)), modulation)
    cv2.multiply(r, mask, dst=r)
    return r


def whitened_departure_score(
    derivative: np.ndarray,
    background: np.ndarray,
    modulation: np.ndarray,
    mask: np.ndarray,
    *,
    highpass_sigma_px: float,
    energy_sigma_px: float,
) -> np.ndarray:
    """Local energy of the prewhitened departure, in sigmas of the high-frequency noise.

    1. residual ``r = (D - background) * B`` (noise made uniform over the modulation, as
       in :func:`departure_score`);
    2. prewhitening: ``h = r - G_hp * r``, the Gaussian low-pass taken as a normalised
       convolution over ``mask`` (no bias at the fringe-region boundary). The residual's
       spectrum is red (texture curvature); removing what varies over more than a few
       pixels flattens it, so the scale of ``h`` is that of the measurement noise, not of
       the texture;
    3. ``h`` in robust sigmas: ``h / c_h``, ``c_h`` the normal-consistent MAD of ``h`` over
       ``mask``;
    4. local energy above the noise floor: ``e = G_e * (h / c_h)^2``,
       ``score = sqrt(max(e - median(e), 0) / w0)``, ``w0`` the centre weight of ``G_e``
       and the median over ``mask``. A single-pixel departure of ``a`` sigmas scores
       about ``a``, plain noise mostly 0 (so the hysteresis threshold keeps its meaning);
       the scattered positive and negative pixels of a sharp defect's derivative
       signature add in quadrature instead of cancelling (a linear matched filter would
       need the signature, which the strong local slopes of dirt scramble).

    Both medians are taken on an evenly strided subsample of about 16384 pixels (noise is
    stationary; the standard error of the MAD is then about 1 %). A full per-segment
    spectral estimate (Welch) with an FFT matched filter was not used: it costs several
    FFTs of the image, while this is a few passes of OpenCV kernels (within the 0.05 s
    per segment budget) and flattens the measured spectra to within a factor of a few
    over the band of sharp defects.

    Parameters
    ----------
    derivative, background : ndarray of shape (h, w), float32
        Signed phase derivative and its background (rad/px), one pyramid level.
    modulation : ndarray of shape (h, w), float32
        ``B``, grey levels.
    mask : ndarray of shape (h, w), bool
        Where to search (the fringe region, or part of it); ``h`` is 0 outside, so the
        score there is at most the energy that the window spreads over the boundary.
    highpass_sigma_px : float
        Sigma (px of this grid) of the Gaussian low-pass removed (the prewhitening).
    energy_sigma_px : float
        Sigma (px) of the Gaussian window of the local energy.

    Returns
    -------
    ndarray of shape (h, w), float32
        Score in sigmas of the whitened noise (0 everywhere when ``mask`` is empty or the
        whitened residual is 0).
    """
    check_same_shape(
        [derivative, background, modulation, mask],
        ["derivative", "background", "modulation", "mask"],
    )
    if not (highpass_sigma_px > 0 and energy_sigma_px > 0):
        raise ValueError(
            "highpass_sigma_px and energy_sigma_px: must be > 0, got "
            f"{highpass_sigma_px!r} and {energy_sigma_px!r}"
        )
    mb = np.asarray(mask, bool)
    m = mb.astype(np.float32)
    r = _masked_residual(derivative, background, modulation, m)
    weight = cv2.max(_gaussian(m, highpass_sigma_px), 1e-3)
    h = cv2.subtract(r, cv2.divide(_gaussian(r, highpass_sigma_px), weight))
    cv2.multiply(h, m, dst=h)
    mad = _subsample_median(cv2.absdiff(h, 0.0), mb, _TIER_SAMPLES)
    if mad is None or not mad > 0:
        return np.zeros_like(h)
    c_h = _MAD_TO_SIGMA * mad
    energy = _gaussian(cv2.multiply(h, h), energy_sigma_px)
    floor = _subsample_median(energy, mb, _TIER_SAMPLES) or 0.0
    # (e - floor) / (c_h^2 w0) in one pass, then the square root of its positive part
    scale = 1.0 / (c_h * c_h * _gaussian_peak_weight(energy_sigma_px))
    excess = cv2.addWeighted(energy, scale, energy, 0.0, -floor * scale)
    return cv2.sqrt(cv2.max(excess, 0.0))


def _second_derivative_kernels(sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """1-D Gaussian ``g`` (unit sum) and its second derivative ``g''`` (zero sum), 3.5 sigma."""
    r = max(2, int(math.ceil(3.5 * sigma)))
    d = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-0.5 * (d / sigma) ** 2)
    g /= g.sum()
    g2 = (d * d / sigma**4 - 1.0 / sigma**2) * g
    g2 -= g2.mean()  # exactly zero sum: a constant residual gives no response
    return g.astype(np.float32), g2.astype(np.float32)


def bump_curvature_score(
    derivative: np.ndarray,
    background: np.ndarray,
    modulation: np.ndarray,
    mask: np.ndarray,
    *,
    axis: str,
    sigmas_px: tuple[float, ...],
) -> np.ndarray:
    """Matched filter for broad shallow bumps and dents, in robust sigmas of its output.

    The derivative of the phase along the pattern axis follows the surface curvature along
    that axis (the reflected screen coordinate moves with the slope). A compact bump of
    height profile ``z(x, y)`` therefore leaves ``d^2 z / d axis^2`` in the residual
    ``r = (D - background) * B``: negative at its crown, positive around it, with zero
    integral, so smoothing ``r`` cancels it. The matched template is that curvature:
    for a Gaussian bump of sigma ``s`` it is ``d^2 G_s / d axis^2`` (separable: the second
    derivative of a Gaussian along the axis, a Gaussian across it). Per scale ``s``:

    1. ``q_s = r * d^2 G_s / d axis^2`` (``r`` is 0 outside ``mask``);
    2. ``q_s`` in robust sigmas: ``|q_s| / (1.4826 median |q_s|)``, the median over the
       part of ``mask`` where the template's support lies inside it (all of ``mask`` if
       there is none; subsampled, as in :func:`whitened_departure_score`);

    and the score is the largest over the scales. The normalisation of each scale by its
    own spread makes it a constant false-alarm rate for the texture at that scale (the
    residual is coloured: orange peel, what the background leaves of the part's shape).

    Parameters
    ----------
    derivative, background : ndarray of shape (h, w), float32
        Signed phase derivative and its background (rad/px), one pyramid level.
    modulation : ndarray of shape (h, w), float32
        ``B``, grey levels.
    mask : ndarray of shape (h, w), bool
        Fringe region.
    axis : {"x", "y"}
        The axis of the derivative.
    sigmas_px : tuple of float
        Bump sigmas (px of this grid), each > 0.

    Returns
    -------
    ndarray of shape (h, w), float32
        Score in sigmas (0 everywhere when ``mask`` is empty).
    """
    check_same_shape(
        [derivative, background, modulation, mask],
        ["derivative", "background", "modulation", "mask"],
    )
    check_axis(axis)
    if not sigmas_px or not all(s > 0 for s in sigmas_px):
        raise ValueError(f"sigmas_px: must be a non-empty list of values > 0, got {sigmas_px!r}")
    mb = np.asarray(mask, bool)
    r = _masked_residual(derivative, background, modulation, mb.astype(np.float32))
    best = np.zeros_like(r)
    # distance to the mask's boundary (the image border counts): the spread of each scale
    # is taken where the template's support lies inside the mask, since at the boundary
    # the cut-off residual responds too
    dist = cv2.distanceTransform(
        cv2.copyMakeBorder(mb.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0),
        cv2.DIST_C,
        3,
    )[1:-1, 1:-1]
    for s in sigmas_px:
        g, g2 = _second_derivative_kernels(float(s))
        kx, ky = (g2, g) if axis == "x" else (g, g2)
        q = cv2.sepFilter2D(r, cv2.CV_32F, kx, ky, borderType=cv2.BORDER_CONSTANT)
        q = cv2.absdiff(q, 0.0)
        inner = dist > len(g) // 2
        mad = _subsample_median(q, inner if inner.any() else mb, _TIER_SAMPLES)
        if mad is None or not mad > 0:
            continue
        cv2.max(best, cv2.multiply(q, 1.0 / (_MAD_TO_SIGMA * mad)), dst=best)
    return best
