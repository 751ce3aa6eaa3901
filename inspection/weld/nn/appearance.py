"""Synthetic defect appearance: alpha blending, and a procedural fallback for the GAN.

The weld paper (Section 3) alpha-blends the generated patch "back into the original image
with randomised mixing weights, width, edge softness, and additive sensor noise". Width is
decided where the curve is rasterised (the simulator); the rest happens here:

- :func:`blend_defect` -- soft-edged alpha blend plus sensor noise, confined to the
  softened mask (every pixel farther than ``ceil(3 * edge_softness)`` px from the mask is
  returned unchanged, bit for bit).
- :func:`procedural_defect` -- an appearance without a trained generator: shading of the
  clean image darkened or brightened along the mask, streak texture along the defect's
  direction and (for scratches) specular streaks.
- :func:`remove_bead` -- the surface without its weld bead under a missing weld's mask,
  filled in from the bare surface around it (the simulator renders a missing weld by
  leaving the bead out, so the label covers bare metal, not a darkened bead).
- :func:`synthesize_defect` -- draw the random parameters, make the appearance (GAN or
  procedural) on the mask's bounding box, blend it in.

Images are (H, W, 3) RGB, uint8 (or float in [0, 1]); masks are (H, W) bool. All randomness
comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import math
from typing import Literal

import cv2
import numpy as np

from inspection.weld.nn.gan import PatchGenerator, generate_defect

__all__ = ["blend_defect", "procedural_defect", "remove_bead", "synthesize_defect"]

DefectKind = Literal["scratch", "missing_weld"]


def _as_unit_float(image: np.ndarray, name: str) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{name} must be an (H, W, 3) RGB array, got shape {image.shape}")
    if image.dtype == np.uint8:
        return image.astype(np.float32) / np.float32(255.0)
    if np.issubdtype(image.dtype, np.floating):
        return image.astype(np.float32)
    raise ValueError(f"{name} must be uint8 or float in [0, 1], got dtype {image.dtype}")


def _like(result: np.ndarray, reference: np.ndarray) -> np.ndarray:
    result = np.clip(result, 0.0, 1.0)
    if reference.dtype == np.uint8:
        return np.rint(result * 255.0).astype(np.uint8)
    return result.astype(reference.dtype)


def _as_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    mask = np.asarray(mask)
    if mask.shape != shape:
        raise ValueError(f"mask has shape {mask.shape}, expected {shape} (the image's H, W)")
    return mask.astype(bool)


def _blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur with a kernel of radius ceil(3 sigma): exactly 0 beyond that radius."""
    radius = max(1, math.ceil(3.0 * sigma))
    return cv2.GaussianBlur(
        image, (2 * radius + 1, 2 * radius + 1), sigma, borderType=cv2.BORDER_REPLICATE
    )


def blend_defect(
    clean: np.ndarray,
    generated: np.ndarray,
    mask: np.ndarray,
    alpha: float,
    edge_softness: float,
    noise_sigma: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Alpha-blend a generated defect appearance into a clean image.

    ``out = clean + a * (generated - clean) + (a / alpha) * n`` with the soft alpha
    ``a = alpha * G_s * mask`` (``G_s`` a Gaussian of sigma ``edge_softness`` px, truncated at
    ``ceil(3 s)`` px) and ``n`` Gaussian sensor noise of sigma ``noise_sigma``.

    Parameters
    ----------
    clean : ndarray of shape (H, W, 3), uint8 or float in [0, 1]
    generated : ndarray of shape (H, W, 3), uint8 or float in [0, 1]
        The defect appearance (GAN output or :func:`procedural_defect`).
    mask : ndarray of shape (H, W), bool
    alpha : float in [0, 1]
        Mixing weight at the mask's core.
    edge_softness : float >= 0
        Sigma of the edge blur, px. 0 gives a hard edge.
    noise_sigma : float >= 0
        Sensor noise sigma in 8-bit grey levels, added only under the soft mask.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of shape (H, W, 3), the dtype of ``clean``
        Pixels where the soft alpha is 0 are exactly those of ``clean``.
    """
    base = _as_unit_float(clean, "clean")
    gen = _as_unit_float(generated, "generated")
    if gen.shape != base.shape:
        raise ValueError(f"generated has shape {gen.shape}, expected {base.shape} (as clean)")
    hard = _as_mask(mask, base.shape[:2]).astype(np.float32)
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must be in [0, 1], got {alpha}")
    if edge_softness < 0 or noise_sigma < 0:
        raise ValueError(
            f"edge_softness and noise_sigma must be >= 0, got {edge_softness}, {noise_sigma}"
        )
    soft = _blur(hard, edge_softness) if edge_softness > 0 else hard
    weight = (np.float32(alpha) * soft)[..., None]
    out = base + weight * (gen - base)
    if noise_sigma > 0 and alpha > 0:
        noise = rng.normal(0.0, noise_sigma / 255.0, size=base.shape).astype(np.float32)
        out = out + noise * soft[..., None]
    out = np.where(weight > 0, out, base)
    return _like(out, np.asarray(clean))


def _streak_noise(
    shape: tuple[int, int], angle_rad: float, length_px: float, rng: np.random.Generator
) -> np.ndarray:
    """Zero-mean, unit-std noise smeared along ``angle_rad`` (image x to the right, y down)."""
    noise = rng.standard_normal(shape).astype(np.float32)
    size = max(3, int(2 * round(length_px / 2) + 1))
    kernel = np.zeros((size, size), np.float32)
    c = size // 2
    dx, dy = math.cos(angle_rad), math.sin(angle_rad)
    cv2.line(
        kernel,
        (round(c - dx * c), round(c - dy * c)),
        (round(c + dx * c), round(c + dy * c)),
        1.0,
        1,
    )
    kernel /= kernel.sum()
    streaks = cv2.filter2D(noise, -1, kernel, borderType=cv2.BORDER_REFLECT)
    return (streaks - streaks.mean()) / (streaks.std() + 1e-6)


def _mask_axis_angle(mask: np.ndarray) -> float:
    """Direction of the mask's principal axis (radians, image frame), 0 for a blob."""
    moments = cv2.moments(mask.astype(np.uint8), binaryImage=True)
    return 0.5 * math.atan2(2.0 * moments["mu11"], moments["mu20"] - moments["mu02"])


def procedural_defect(
    clean: np.ndarray,
    mask: np.ndarray,
    kind: DefectKind,
    rng: np.random.Generator,
    *,
    contrast: float | None = None,
    polarity: int | None = None,
) -> np.ndarray:
    """A defect appearance made without a trained generator (the GAN's fallback).

    The clean image is split into shading (Gaussian low-pass, sigma about twice the mask's
    width) and detail. The appearance keeps the shading, scaled by ``1 + polarity *
    contrast``, replaces most detail with streak noise smeared along the mask's principal
    axis, and for scratches adds a few narrow specular streaks. A scratch's polarity is
    random (a bright flank catching the spotlight, or a dark groove); a missing weld is
    darker and smoother (no bead to scatter light). Blend it in with :func:`blend_defect`,
    which adds the soft edges and sensor noise.

    Parameters
    ----------
    clean : ndarray of shape (H, W, 3), uint8 or float in [0, 1]
    mask : ndarray of shape (H, W), bool
        Where the defect is; it sets the direction and the scale of the texture.
    kind : {"scratch", "missing_weld"}
    rng : numpy.random.Generator
    contrast : float, optional
        Relative change of the shading; drawn from U(0.15, 0.45) for scratches and
        U(0.3, 0.7) for missing welds when omitted.
    polarity : {+1, -1}, optional
        Brighten or darken; random for scratches, -1 for missing welds when omitted.

    Returns
    -------
    ndarray of shape (H, W, 3), the dtype of ``clean``, values in [0, 1] / [0, 255]
        The appearance over the whole input (only the part under the soft mask is used).
    """
    base = _as_unit_float(clean, "clean")
    hard = _as_mask(mask, base.shape[:2])
    if kind not in ("scratch", "missing_weld"):
        raise ValueError(f"unknown defect kind {kind!r}; valid: scratch, missing_weld")
    if polarity not in (None, 1, -1):
        raise ValueError(f"polarity must be +1 or -1, got {polarity}")
    if kind == "scratch":
        contrast = float(rng.uniform(0.15, 0.45)) if contrast is None else contrast
        polarity = int(rng.choice([-1, 1])) if polarity is None else polarity
        detail_kept, texture_gain = 0.3, 0.06
    else:
        contrast = float(rng.uniform(0.3, 0.7)) if contrast is None else contrast
        polarity = -1 if polarity is None else polarity
        detail_kept, texture_gain = 0.1, 0.02
    width_px = (
        2.0 * float(cv2.distanceTransform(hard.astype(np.uint8), cv2.DIST_L2, 3).max())
        if hard.any()
        else 2.0
    )
    shading = _blur(base, max(2.0, 2.0 * width_px))
    angle = _mask_axis_angle(hard) if hard.any() else 0.0
    texture = _streak_noise(base.shape[:2], angle, max(7.0, 4.0 * width_px), rng)
    look = shading * (1.0 + polarity * contrast) + detail_kept * (base - shading)
    look = look + (texture_gain * texture * shading.mean(axis=2))[..., None]
    if kind == "scratch":
        glints = _streak_noise(base.shape[:2], angle, max(15.0, 8.0 * width_px), rng)
        streak = (glints > np.quantile(glints, 0.95)).astype(np.float32)
        look = look + (float(rng.uniform(0.2, 0.5)) * _blur(streak, 0.7))[..., None]
    return _like(look, np.asarray(clean))


def remove_bead(
    image: np.ndarray,
    mask: np.ndarray,
    *,
    along: tuple[float, float] | None = None,
    grow_px: int = 1,
) -> np.ndarray:
    """The image with the weld bead under ``mask`` taken out: what a missing weld shows.

    Each pixel of ``mask`` grown by ``grow_px`` (a square; it takes the bead's last bright
    or shadowed pixel at the band's edge too) is filled from the bare surface on both
    sides of the seam: walking from the pixel across the seam (perpendicular to
    ``along``) both ways to the first pixel outside the grown mask, it gets the mean of
    the two pixels found there and the next one out on each side, weighted by the
    inverse walking distance. So the surface beside the seam is continued across it,
    and the bead that resumes at the stretch's ends is never a source (Telea's
    inpainting, ``cv2.inpaint``, fills from the whole rim and smears the bead's ends into
    the gap). Pixels whose walk leaves the image on both sides are filled by
    ``cv2.inpaint`` (``INPAINT_TELEA``). Nothing is random.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8 or float in [0, 1]
    mask : ndarray of shape (H, W), bool
        A missing weld's mask (its label).
    along : (dx, dy), optional
        The seam's direction in the image (x to the right, y down; any length), e.g. its
        projected centre line. Default: the mask's principal axis, which is the seam's
        direction only when the stretch is longer than the bead is wide in the view.
    grow_px : int >= 0
        Pixels beyond the mask that are filled as well.

    Returns
    -------
    ndarray of shape (H, W, 3), the dtype of ``image``
        Pixels farther than ``grow_px`` from the mask are those of ``image``, bit for bit.
    """
    src = np.asarray(image)
    base = _as_unit_float(src, "image")
    hard = _as_mask(mask, base.shape[:2])
    if grow_px < 0:
        raise ValueError(f"grow_px must be >= 0, got {grow_px}")
    if not hard.any():
        return src.copy()
    region = hard.astype(np.uint8)
    if grow_px > 0:
        region = cv2.dilate(region, np.ones((2 * grow_px + 1, 2 * grow_px + 1), np.uint8))
    inside = region.astype(bool)
    if inside.all():
        return src.copy()  # no bare surface to fill from
    if along is None:
        angle = _mask_axis_angle(hard)
        along = (math.cos(angle), math.sin(angle))
    dx, dy = float(along[0]), float(along[1])
    norm = math.hypot(dx, dy)
    if not np.isfinite(norm) or norm == 0:
        raise ValueError(f"along must be a nonzero finite direction, got {along}")
    nx, ny = -dy / norm, dx / norm  # across the seam
    h, w = inside.shape
    ys, xs = np.nonzero(inside)
    reach = int(math.ceil(math.hypot(*np.ptp(np.c_[xs, ys], axis=0)))) + 2

    def side(sign: float) -> tuple[np.ndarray, np.ndarray]:
        """Mean colour of the first two pixels outside the grown mask, and the distance."""
        colour = np.zeros((len(ys), 3), np.float32)
        dist = np.full(len(ys), np.inf, np.float32)
        todo = np.ones(len(ys), bool)
        for t in range(1, reach + 1):
            if not todo.any():
                break
            cx = np.rint(xs + sign * t * nx).astype(np.int64)
            cy = np.rint(ys + sign * t * ny).astype(np.int64)
            gone = todo & ((cx < 0) | (cx >= w) | (cy < 0) | (cy >= h))
            todo &= ~gone
            ok = todo.copy()
            ok[ok] = ~inside[cy[ok], cx[ok]]
            if ok.any():
                fx = np.rint(xs[ok] + sign * (t + 1) * nx).astype(np.int64).clip(0, w - 1)
                fy = np.rint(ys[ok] + sign * (t + 1) * ny).astype(np.int64).clip(0, h - 1)
                near = base[cy[ok], cx[ok]]
                far = np.where(inside[fy, fx][:, None], near, base[fy, fx])
                colour[ok] = 0.5 * (near + far)
                dist[ok] = t
                todo &= ~ok
        return colour, dist

    c_pos, d_pos = side(1.0)
    c_neg, d_neg = side(-1.0)
    w_pos = np.where(np.isfinite(d_pos), 1.0 / d_pos, 0.0)[:, None]
    w_neg = np.where(np.isfinite(d_neg), 1.0 / d_neg, 0.0)[:, None]
    total = w_pos + w_neg
    filled = base.copy()
    found = total[:, 0] > 0
    filled[ys[found], xs[found]] = (w_pos * c_pos + w_neg * c_neg)[found] / total[found]
    if not found.all():
        lost = np.zeros_like(region)
        lost[ys[~found], xs[~found]] = 1
        known = np.rint(np.clip(filled, 0.0, 1.0) * 255.0).astype(np.uint8)
        telea = cv2.inpaint(known, lost, 3.0, cv2.INPAINT_TELEA).astype(np.float32) / 255.0
        filled[ys[~found], xs[~found]] = telea[ys[~found], xs[~found]]
    out = src.copy()
    out[inside] = _like(filled, src)[inside]
    return out


def synthesize_defect(
    image: np.ndarray,
    mask: np.ndarray,
    kind: DefectKind,
    rng: np.random.Generator,
    *,
    generator: PatchGenerator | None = None,
    alpha_range: tuple[float, float] = (0.7, 1.0),
    softness_range: tuple[float, float] = (0.5, 1.5),
    noise_range: tuple[float, float] = (0.0, 3.0),
    remove_bead: bool = False,
    along: tuple[float, float] | None = None,
) -> np.ndarray:
    """Paint one defect into an image: random blend parameters, GAN or procedural look.

    With ``remove_bead`` a missing weld is painted on the bead-free surface: the crop is
    first passed through :func:`remove_bead` (module function) under the mask, and both
    the appearance (GAN or procedural) and the blend start from that bare surface, so no
    share of the bead survives the alpha blend. The procedural look then darkens the
    bare surface only by U(0, 0.2) (a shallow groove or shadow) instead of the U(0.3,
    0.7) that stood in for the missing bead. Without it (the behaviour of the models up
    to weld-net-6dc3edd12979) the bead stays under the label and is only darkened.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
        A clean RGB image (a whole view or its ROI).
    mask : ndarray of shape (H, W), bool
        The rasterised defect (also the label to train on).
    kind : {"scratch", "missing_weld"}
    rng : numpy.random.Generator
    generator : PatchGenerator, optional
        A trained :class:`~inspection.weld.nn.gan.PatchGenerator`; the procedural fallback
        when None.
    alpha_range, softness_range, noise_range : (float, float)
        Uniform ranges of ``alpha``, ``edge_softness`` (px) and ``noise_sigma`` (grey
        levels) for :func:`blend_defect`.

    Returns
    -------
    ndarray of shape (H, W, 3), uint8
        Only the mask's bounding box grown by the blend radius differs from ``image``.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(
            f"image must be an (H, W, 3) uint8 RGB array, got shape {image.shape} dtype {image.dtype}"
        )
    hard = _as_mask(mask, image.shape[:2])
    if not hard.any():
        return image.copy()
    alpha = float(rng.uniform(*alpha_range))
    softness = float(rng.uniform(*softness_range))
    noise = float(rng.uniform(*noise_range))
    rows, cols = np.nonzero(hard)
    margin = math.ceil(3.0 * softness) + 8
    r0, r1 = max(0, rows.min() - margin), min(image.shape[0], rows.max() + margin + 1)
    c0, c1 = max(0, cols.min() - margin), min(image.shape[1], cols.max() + margin + 1)
    crop, crop_mask = image[r0:r1, c0:c1], hard[r0:r1, c0:c1]
    bare = remove_bead and kind == "missing_weld"
    if bare:
        crop = _remove_bead(crop, crop_mask, along=along)
    if generator is None:
        contrast = float(rng.uniform(0.0, 0.2)) if bare else None
        look = procedural_defect(crop, crop_mask, kind, rng, contrast=contrast)
    else:
        look = generate_defect(generator, crop, crop_mask)
    out = image.copy()
    out[r0:r1, c0:c1] = blend_defect(crop, look, crop_mask, alpha, softness, noise, rng)
    return out


_remove_bead = remove_bead  # synthesize_defect's keyword of the same name shadows it
