"""Phase measurement: fringe model fit, wrapped phase, modulation, unwrapping, derivative.

archive-v1 records image ``n`` of a segment as ``I_n = A + B cos(phi + delta_n)`` for any
``N >= 3`` known shifts ``delta_n``. Writing ``C = B cos(phi)`` and ``S = B sin(phi)``,

    I_n = A + C cos(delta_n) - S sin(delta_n),

which is linear in ``(A, C, S)``: the least-squares solution (synchronous detection) is a
fixed weighted sum of the images, ``phi = atan2(S, C)`` and ``B = hypot(C, S)``. This holds
for every schedule; the paint paper's seven-frame closed form (its Eq. 3) is one special
case, valid only for quarter-period shifts (see :func:`wrapped_phase_seven_step`).

All maps are float32, (H, W), in the pixel frame of the segment images (OpenCV convention:
x to the right, y down). Phases are in radians, modulation and ambient in image grey levels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from inspection.paint._validate import check_axis, check_image, check_images, check_shifts

__all__ = [
    "FringeFit",
    "phase_shift_weights",
    "fit_fringe_model",
    "wrapped_phase",
    "fringe_modulation",
    "wrapped_phase_seven_step",
    "unwrap_phase",
    "phase_derivative",
]

TWO_PI = 2.0 * np.pi
# Rows per strip in the fringe fit: 2 float32 strips of a 2048-wide image plus the N uint8
# input strips stay in the L2 cache, so each weighted sum reads its inputs from cache.
_STRIP_ROWS = 32
# Reciprocal condition number below which a shift schedule is called degenerate.
_MIN_RCOND = 1e-8
# The derivative quantises phase to 16 bits (see ``phase_derivative``).
_Q16 = 65536.0 / TWO_PI


@dataclass(frozen=True)
class FringeFit:
    """Least-squares fit of ``I_n = A + C cos(delta_n) - S sin(delta_n)`` at every pixel.

    Attributes
    ----------
    c, s : ndarray of shape (H, W), float32
        ``C = B cos(phi)`` and ``S = B sin(phi)``, grey levels.
    ambient : ndarray of shape (H, W), float32, or None
        ``A`` (ambient light plus offset), grey levels; only when requested.
    """

    c: np.ndarray
    s: np.ndarray
    ambient: np.ndarray | None = None


def phase_shift_weights(
    phase_shifts_rad: Sequence[float], *, ambient_drift: bool = False
) -> np.ndarray:
    """Least-squares weights that turn N phase-shifted images into ``(A, C, S)``.

    Solves the normal equations of ``I_n = A + C cos(delta_n) - S sin(delta_n)``
    (archive-v1 fringe model) once for the schedule; the per-pixel fit is then the weighted
    sum ``[A, C, S] = W @ [I_1 .. I_N]``.

    Parameters
    ----------
    phase_shifts_rad : sequence of N floats
        The known shifts ``delta_n`` in radians, in image order. Any N >= 3.
    ambient_drift : bool
        Also fit a linear drift of the ambient over the capture sequence,
        ``A + A' (n - (N - 1) / 2)`` (slow stray-light change between frames); needs N >= 4.
        The drift is estimated and discarded, so it no longer leaks into ``C`` and ``S``.

    Returns
    -------
    ndarray of shape (3, N), float64
        Rows: weights for ``A``, ``C``, ``S``.

    Raises
    ------
    ValueError
        Fewer than 3 shifts (4 with ``ambient_drift``), non-finite shifts, or a degenerate
        schedule whose normal matrix is singular (for example all shifts equal, or only two
        distinct shifts half a period apart), so that ``A``, ``C`` and ``S`` cannot be told
        apart.
    """
    shifts = check_shifts(phase_shifts_rad)
    n = shifts.size
    columns = [np.ones(n), np.cos(shifts), -np.sin(shifts)]
    if ambient_drift:
        if n < 4:
            raise ValueError(
                f"phase_shifts_rad: fitting an ambient drift needs at least 4 shifts, got {n}"
            )
        columns.append(np.arange(n) - (n - 1) / 2.0)
    design = np.stack(columns, axis=1)
    normal = design.T @ design
    rcond = 1.0 / np.linalg.cond(normal)
    if not np.isfinite(rcond) or rcond < _MIN_RCOND:
        raise ValueError(
            f"phase_shifts_rad: degenerate schedule {np.round(shifts, 4).tolist()}: the normal "
            f"matrix of the fringe model is singular (reciprocal condition {rcond:.2e}); the "
            "shifts must sample the fringe period at 3 or more distinct phases"
        )
    weights = np.linalg.solve(normal, design.T)
    return weights[:3]


def _weighted_sum(images: Sequence[np.ndarray], w: np.ndarray, out: np.ndarray) -> None:
    """``out = sum_n w[n] * images[n]`` in float32 with OpenCV's SIMD ``addWeighted``."""
    cv2.addWeighted(images[0], float(w[0]), images[1], float(w[1]), 0.0, dst=out, dtype=cv2.CV_32F)
    for im, wn in zip(images[2:], w[2:], strict=True):
        cv2.addWeighted(out, 1.0, im, float(wn), 0.0, dst=out, dtype=cv2.CV_32F)


def fit_fringe_model(
    images: Sequence[np.ndarray],
    phase_shifts_rad: Sequence[float],
    *,
    ambient_drift: bool = False,
    with_ambient: bool = False,
) -> FringeFit:
    """Fit the archive-v1 fringe model at every pixel (synchronous detection).

    Parameters
    ----------
    images : sequence of N ndarrays of shape (H, W), uint8 or uint16
        The phase-shifted images of one segment, in the order of ``phase_shifts_rad``.
    phase_shifts_rad : sequence of N floats
        The displayed shifts ``delta_n``, radians; any N >= 3 (see
        :func:`phase_shift_weights`).
    ambient_drift : bool
        Fit and discard a linear ambient drift over the sequence (N >= 4).
    with_ambient : bool
        Also return the ambient ``A`` (one more weighted sum).

    Returns
    -------
    FringeFit
        ``c``, ``s`` (and ``ambient``) as float32 (H, W) maps in grey levels.

    Notes
    -----
    The images are read once, in strips of rows small enough for the CPU cache; each output
    strip is a chain of ``cv2.addWeighted`` calls (float32, SIMD), which converts the integer
    images on the fly, so no float copy of the image stack is ever made.
    """
    imgs = check_images(images)
    weights = phase_shift_weights(
        check_shifts(phase_shifts_rad, len(imgs)), ambient_drift=ambient_drift
    )
    h, w = imgs[0].shape
    c = np.empty((h, w), np.float32)
    s = np.empty((h, w), np.float32)
    a = np.empty((h, w), np.float32) if with_ambient else None
    for y0 in range(0, h, _STRIP_ROWS):
        rows = slice(y0, min(y0 + _STRIP_ROWS, h))
        strip = [im[rows] for im in imgs]
        _weighted_sum(strip, weights[1], c[rows])
        _weighted_sum(strip, weights[2], s[rows])
        if a is not None:
            _weighted_sum(strip, weights[0], a[rows])
    return FringeFit(c=c, s=s, ambient=a)


def _as_f32(x: np.ndarray, name: str) -> np.ndarray:
    check_image(x, name)
    return np.ascontiguousarray(x, dtype=np.float32)


def wrapped_phase(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Wrapped phase ``phi = atan2(S, C)`` in ``[0, 2 pi)`` (paint paper Eq. 2 inverted).

    Parameters
    ----------
    c, s : ndarray of shape (H, W)
        ``B cos(phi)`` and ``B sin(phi)`` from :func:`fit_fringe_model`.

    Returns
    -------
    ndarray of shape (H, W), float32
        Phase in radians, ``[0, 2 pi)`` (OpenCV ``cv2.phase``, error below 2e-4 rad).
    """
    c, s = _as_f32(c, "c"), _as_f32(s, "s")
    if c.shape != s.shape:
        raise ValueError(f"s: shape {s.shape} differs from c shape {c.shape}")
    return cv2.phase(c, s)


def fringe_modulation(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Fringe modulation ``B = hypot(C, S)`` (the amplitude of paint paper Eq. 2).

    Returns
    -------
    ndarray of shape (H, W), float32
        Modulation in grey levels (the same units as the images).
    """
    c, s = _as_f32(c, "c"), _as_f32(s, "s")
    if c.shape != s.shape:
        raise ValueError(f"s: shape {s.shape} differs from c shape {c.shape}")
    return cv2.magnitude(c, s)


def wrapped_phase_seven_step(
    images: Sequence[np.ndarray], first_shift_rad: float = 0.0
) -> np.ndarray:
    """Seven-frame closed-form phase of the paint paper, Eq. 3, for quarter-period shifts.

    ``tan(psi) = [(I1 - I7) - 3 (I3 - I5)] / [4 I4 - 2 (I2 + I6)]`` holds when the shifts
    step by exactly ``pi / 2`` (``delta_n = first_shift_rad + (n - 1) pi / 2``). With the
    archive-v1 convention ``I_n = A + B cos(phi + delta_n)`` the numerator equals
    ``-8 B sin(psi)`` and the denominator ``8 B cos(psi)``, where ``psi = phi + delta_4`` is
    the phase of the centre frame; this function returns ``phi``.

    It is kept as the special case it is: the paper's own Eq. 1 displays seven patterns
    shifted by ``2 pi / 7``, for which this formula is wrong (errors of the order of a
    radian that vary with ``phi``). Use :func:`fit_fringe_model` for real captures.

    Parameters
    ----------
    images : sequence of 7 ndarrays of shape (H, W), uint8 or uint16
    first_shift_rad : float
        ``delta_1``, radians.

    Returns
    -------
    ndarray of shape (H, W), float32
        Phase in ``[0, 2 pi)``.
    """
    imgs = check_images(images)
    if len(imgs) != 7:
        raise ValueError(f"images: the seven-step formula (Eq. 3) needs 7 images, got {len(imgs)}")
    i1, i2, i3, i4, i5, i6, i7 = (im.astype(np.float32) for im in imgs)
    numerator = (i1 - i7) - 3.0 * (i3 - i5)
    denominator = 4.0 * i4 - 2.0 * (i2 + i6)
    psi = np.arctan2(-numerator, denominator)
    centre_shift = first_shift_rad + 3.0 * np.pi / 2.0
    return np.mod(psi - centre_shift, TWO_PI).astype(np.float32)


def unwrap_phase(phase: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Unwrap a wrapped phase map with scikit-image's reliability-guided 2-D unwrapper.

    This is for the exported phase map only: detection needs just the phase derivative,
    which :func:`phase_derivative` gets from the wrapped phase directly.

    Parameters
    ----------
    phase : ndarray of shape (H, W)
        Wrapped phase, radians.
    mask : ndarray of shape (H, W), bool, optional
        Pixels to unwrap (the fringe region); others are ignored and returned as NaN.

    Returns
    -------
    ndarray of shape (H, W), float32
        Unwrapped phase, radians (NaN outside ``mask``).
    """
    from skimage.restoration import unwrap_phase as _sk_unwrap

    phase = check_image(phase, "phase").astype(np.float64)
    if mask is None:
        return _sk_unwrap(phase).astype(np.float32)
    mask = check_image(np.asarray(mask), "mask").astype(bool)
    if mask.shape != phase.shape:
        raise ValueError(f"mask: shape {mask.shape} differs from phase shape {phase.shape}")
    out = np.full(phase.shape, np.nan, np.float32)
    if mask.any():
        unwrapped = _sk_unwrap(np.ma.masked_array(phase, mask=~mask))
        out[mask] = np.ma.getdata(unwrapped)[mask]
    return out


def _mean_of_neighbours(a: np.ndarray, b: np.ndarray, k: float, out: np.ndarray) -> None:
    """``out = k (a + b) / 2`` for int16 ``a``, ``b`` into a float32 view (SIMD, no temporaries)."""
    res = cv2.addWeighted(a, 0.5 * k, b, 0.5 * k, 0.0, dst=out, dtype=cv2.CV_32F)
    if not np.shares_memory(res, out):  # OpenCV allocated instead of writing into the view
        out[...] = res


def phase_derivative(phase: np.ndarray, axis: str, *, absolute: bool = True) -> np.ndarray:
    """Phase derivative along the pattern axis, paint paper Eq. 4: ``D = |d phi / dx|``.

    The derivative of the *unwrapped* phase equals the wrapped difference of the *wrapped*
    phase wherever the true phase changes by less than ``pi`` between neighbouring pixels
    (fringe period above 2 px), so no 2-D unwrapping is needed. The derivative is the
    centred mean of the two neighbouring wrapped forward differences (``numpy.gradient``
    of the unwrapped phase: centred inside, one-sided at the image border).

    Parameters
    ----------
    phase : ndarray of shape (H, W)
        Phase in radians, wrapped or not.
    axis : {"x", "y"}
        The image axis along which the fringes vary (archive-v1 ``pattern.axis``).
    absolute : bool
        Return ``|d phi / d axis|`` as Eq. 4 does (default), or the signed derivative.

    Returns
    -------
    ndarray of shape (H, W), float32
        Radians per pixel.

    Notes
    -----
    The wrap is done by 16-bit integer arithmetic: the phase is quantised to ``2 pi / 65536``
    (1e-4 rad, far below the phase noise of any capture) and differences of int16 values
    wrap modulo 65536, which is the modulo ``2 pi`` of the phase for free.
    """
    check_axis(axis)
    phase = check_image(phase, "phase")
    p = np.asarray(phase, dtype=np.float32)
    lo, hi, _, _ = cv2.minMaxLoc(p)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise ValueError("phase: contains NaN or infinite values")
    if lo < 0.0 or hi > TWO_PI + 1e-3:  # cv2.phase may return 2 pi itself (float32)
        p = np.mod(p, np.float32(TWO_PI), dtype=np.float32)
    # q in [-32768, 32768): the phase in units of 2 pi / 65536, shifted into int16.
    q = cv2.addWeighted(p, _Q16, p, 0.0, -32768.0, dtype=cv2.CV_16S)
    k = 1.0 / _Q16
    d = np.empty(q.shape, np.float32)
    if axis == "x":
        step = np.subtract(q[:, 1:], q[:, :-1])  # int16 wrap-around == wrap to (-pi, pi]
        if step.shape[1] > 1:
            _mean_of_neighbours(step[:, :-1], step[:, 1:], k, d[:, 1:-1])
        d[:, 0] = step[:, 0] * np.float32(k)
        d[:, -1] = step[:, -1] * np.float32(k)
    else:
        step = np.subtract(q[1:], q[:-1])
        if step.shape[0] > 1:
            _mean_of_neighbours(step[:-1], step[1:], k, d[1:-1])
        d[0] = step[0] * np.float32(k)
        d[-1] = step[-1] * np.float32(k)
    if absolute:
        np.abs(d, out=d)
    return d
