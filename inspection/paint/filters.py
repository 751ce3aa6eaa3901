"""The false-defect filters of the paint paper (section 3.3, Figs. 5-6).

* Size / noise filter: pool members below a size criterion are noise
  (:func:`passes_size_filter`).
* Surface-curvature filter: the fringe lines are found with Canny edge detection and a
  probabilistic Hough transform; where the angles of neighbouring lines vary strongly the
  surface is strongly curved, the fringes are distorted, and pool members there must pass a
  stricter rule (:func:`curved_regions`).
* Edge filter: pool members hugging the fringe-region boundary or the image border (the
  artefacts the paper attributes to its windowed DFT at region edges) are removed, by the
  share of the member's footprint near the boundary (:func:`is_edge_artefact`).
"""

from __future__ import annotations

import cv2
import numpy as np

from inspection.paint._validate import check_image, check_same_shape

__all__ = [
    "curved_regions",
    "fringe_line_angle_spread",
    "passes_size_filter",
    "is_edge_artefact",
    "modulation_drop",
    "modulation_washouts",
]

TWO_PI = 2.0 * np.pi
# Canny thresholds on the 8-bit wrapped phase (0..255 over one period, Sobel 3x3, L1
# gradient). A fringe line of constant phase is where the wrapped phase jumps from 255 to 0:
# a gradient of about 4 * 255 = 1020, while the phase ramp between lines gives 8 * 255 / P
# for a fringe period of P pixels (408 at P = 5). The thresholds keep the jumps only.
_WRAP_CANNY_LOW = 600
_WRAP_CANNY_HIGH = 850


def fringe_line_angle_spread(
    phase: np.ndarray,
    mask: np.ndarray,
    *,
    hough_threshold: int = 10,
    min_length_px: float = 6.0,
    max_gap_px: float = 2.0,
    window_px: float = 24.0,
    out_factor: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Local angular spread of the fringe lines, from Canny edges and a Hough transform.

    Fringe lines (iso-phase lines) are the jumps of the wrapped phase; Canny finds them and
    ``cv2.HoughLinesP`` turns them into straight segments. Each segment's orientation
    ``theta`` (undirected, so as the doubled-angle vector ``(cos 2 theta, sin 2 theta)``) is
    drawn into accumulator maps that are box-averaged over ``window_px``; the mean resultant
    length ``R`` of the doubled angles gives the circular standard deviation
    ``sqrt(-2 ln R) / 2`` of the line angles.

    Parameters
    ----------
    phase : ndarray of shape (h, w), float
        Wrapped phase (rad), at any resolution; pixel lengths are in pixels of this grid.
    mask : ndarray of shape (h, w), bool
        Fringe region; edges outside it are ignored.
    hough_threshold, min_length_px, max_gap_px
        ``cv2.HoughLinesP`` accumulator threshold, shortest segment and largest gap.
    window_px : float
        Side of the averaging window.
    out_factor : int
        The accumulators and results are on a grid ``out_factor`` times coarser than the
        input (curvature is low-frequency; only the lines need the finer grid).

    Returns
    -------
    spread : ndarray of shape (h // out_factor, w // out_factor), float32
        Angular standard deviation (rad) of the lines near each cell; 0 where no line.
    support : ndarray of shape (h // out_factor, w // out_factor), float32
        Line pixels (of the input grid) per fringe-region pixel of the window.
    """
    phase = check_image(phase, "phase")
    m = check_image(np.asarray(mask), "mask").astype(np.uint8)
    check_same_shape([phase, m], ["phase", "mask"])
    p = np.asarray(phase, np.float32)
    lo, hi, _, _ = cv2.minMaxLoc(p)
    if lo < 0.0 or hi > TWO_PI + 1e-3:  # cv2.phase may return 2 pi itself (float32)
        p = np.mod(p, np.float32(TWO_PI))
    u8 = cv2.convertScaleAbs(p, alpha=255.0 / TWO_PI)
    edges = cv2.Canny(u8, _WRAP_CANNY_LOW, _WRAP_CANNY_HIGH)
    inner = cv2.erode(m, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    cv2.bitwise_and(edges, inner * np.uint8(255), dst=edges)
    lines = cv2.HoughLinesP(
        edges,
        rho=1,
        theta=np.pi / 45,  # 4 degree bins: quantisation std 0.02 rad << angle_std_rad
        threshold=int(hough_threshold),
        minLineLength=float(min_length_px),
        maxLineGap=float(max_gap_px),
    )
    f = max(1, int(out_factor))
    h, w = p.shape
    shape = (max(1, h // f), max(1, w // f))
    cos_acc = np.zeros(shape, np.float32)
    sin_acc = np.zeros(shape, np.float32)
    count = np.zeros(shape, np.float32)
    if lines is not None:
        seg = np.asarray(lines, np.float64).reshape(-1, 4)
        dx, dy = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
        theta2 = 2.0 * np.arctan2(dy, dx)
        length = np.hypot(dx, dy) + 1.0
        # Rasterise every segment onto the output grid: samples every half cell along it,
        # each carrying its share of the segment's length in input pixels.
        n = np.maximum(2, np.ceil(2.0 * length / f).astype(np.int64) + 1)
        idx = np.repeat(np.arange(seg.shape[0]), n)
        t = (np.arange(idx.size) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n - 1, n)
        x = (seg[idx, 0] + t * dx[idx] + 0.5) / f
        y = (seg[idx, 1] + t * dy[idx] + 0.5) / f
        cell = np.clip(y.astype(np.int64), 0, shape[0] - 1) * shape[1] + np.clip(
            x.astype(np.int64), 0, shape[1] - 1
        )
        wts = (length / n)[idx]
        size = shape[0] * shape[1]
        count = np.bincount(cell, wts, size).reshape(shape).astype(np.float32)
        cos_acc = (
            np.bincount(cell, wts * np.cos(theta2)[idx], size).reshape(shape).astype(np.float32)
        )
        sin_acc = (
            np.bincount(cell, wts * np.sin(theta2)[idx], size).reshape(shape).astype(np.float32)
        )
    k = max(1, int(round(window_px / f)))
    cs = cv2.blur(cos_acc, (k, k), borderType=cv2.BORDER_CONSTANT)
    sn = cv2.blur(sin_acc, (k, k), borderType=cv2.BORDER_CONSTANT)
    density = cv2.blur(count, (k, k), borderType=cv2.BORDER_CONSTANT)
    inside_c = cv2.resize(m.astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    inside = cv2.blur(inside_c, (k, k), borderType=cv2.BORDER_CONSTANT) * float(f * f)
    # line pixels per fringe-region pixel of the window (fair near the region boundary)
    support = density / np.maximum(inside, 1e-3)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(density > 0, np.hypot(cs, sn) / np.maximum(density, 1e-12), 1.0)
        spread = 0.5 * np.sqrt(-2.0 * np.log(np.clip(r, 1e-6, 1.0)))
    return spread.astype(np.float32), support.astype(np.float32)


def curved_regions(
    phase: np.ndarray,
    mask: np.ndarray,
    *,
    hough_threshold: int = 10,
    min_length_px: float = 6.0,
    max_gap_px: float = 2.0,
    window_px: float = 24.0,
    angle_std_rad: float = 0.15,
    min_relative_support: float = 0.25,
    out_factor: int = 1,
    expected_support: np.ndarray | None = None,
) -> np.ndarray:
    """Strongly curved parts of the fringe region: where the fringe-line angles vary.

    A region is curved where the detected fringe lines change direction strongly (angular
    standard deviation above ``angle_std_rad``), and also where the fringes are so
    distorted that hardly any straight line segment is found in them (line support below
    ``min_relative_support`` times the support expected for straight fringes, or times the
    median support when no expectation is given).

    Parameters
    ----------
    phase, mask, hough_threshold, min_length_px, max_gap_px, window_px, out_factor
        See :func:`fringe_line_angle_spread`.
    angle_std_rad : float
        Angular standard deviation (rad) above which a region is curved.
    min_relative_support : float
        Relative line support below which the fringes count as too distorted for lines.
    expected_support : ndarray of shape (h // out_factor, w // out_factor), optional
        Line pixels per fringe pixel that straight fringes would give: one per fringe
        period, ``|d phi / d axis| / (2 pi)`` per pixel of the input grid.

    Returns
    -------
    ndarray of shape (h // out_factor, w // out_factor), bool
        True where the surface is strongly curved (inside the fringe region only).
    """
    spread, support = fringe_line_angle_spread(
        phase,
        mask,
        hough_threshold=hough_threshold,
        min_length_px=min_length_px,
        max_gap_px=max_gap_px,
        window_px=window_px,
        out_factor=out_factor,
    )
    m = np.asarray(mask, np.float32)
    inside = cv2.resize(m, (spread.shape[1], spread.shape[0]), interpolation=cv2.INTER_AREA) > 0.5
    if expected_support is None:
        typical = float(np.median(support[inside])) if inside.any() else 0.0
        sparse = support < min_relative_support * typical
    else:
        check_same_shape([support, expected_support], ["line support", "expected_support"])
        sparse = support < min_relative_support * np.asarray(expected_support, np.float32)
    varied = (spread > angle_std_rad) & ~sparse
    return (varied | sparse) & inside


def passes_size_filter(
    area_px: int,
    min_area_px: int,
    max_area_px: float = np.inf,
    *,
    extent_px: float = 0.0,
    max_extent_px: float = np.inf,
) -> bool:
    """Size / noise filter: a defect has between ``min_area_px`` and ``max_area_px`` pixels
    and is at most ``max_extent_px`` across (``extent_px``: its bounding-box diagonal).

    Below the minimum it is noise (the paper's size criterion); above the maxima it is
    the part's own shape that the background did not follow (a stretch of feature line or
    rolled edge), not a defect.
    """
    return int(min_area_px) <= int(area_px) <= max_area_px and extent_px <= max_extent_px


def is_edge_artefact(
    footprint: np.ndarray,
    boundary_distance_px: np.ndarray,
    *,
    margin_px: float,
    max_fraction: float,
) -> bool:
    """Edge filter: does a pool member hug the fringe-region boundary?

    A real defect lies inside the fringe region; the artefacts of region edges (the
    paper's WDFT edge effects, rolled part edges, cut-outs) run along the boundary. When
    more than ``max_fraction`` of the member's footprint lies within ``margin_px`` of the
    boundary, the member hugs it and is an edge artefact.

    The paper also uses the Canny edges of the pool here; on the tuning data the member's
    Canny outline added nothing to its footprint (true defects had none of their footprint
    in a 6 px band, edge artefacts nearly all of it), so the footprint alone is tested.

    Parameters
    ----------
    footprint : ndarray of shape (h, w), bool
        The member's footprint pixels (a window around the member).
    boundary_distance_px : ndarray of shape (h, w), float
        Distance to the nearest non-fringe pixel or the image border (px).
    margin_px : float
        Width of the boundary band (px).
    max_fraction : float
        Largest share of footprint pixels inside the band for a real defect.

    Returns
    -------
    bool
    """
    check_same_shape([footprint, boundary_distance_px], ["footprint", "boundary_distance_px"])
    if not footprint.any():
        return False
    in_band = float(np.mean(boundary_distance_px[footprint] < margin_px))
    return in_band > max_fraction


def modulation_drop(
    footprint: np.ndarray, modulation: np.ndarray, region: np.ndarray, *, ring_px: int = 6
) -> float:
    """Fringe modulation in a member's footprint relative to its surroundings.

    A sharp defect (dirt, spits: 0.5-1.5 mm, slopes of several mrad that change within a
    pixel) spreads the rays that one pixel collects over many screen points, so the
    fringes wash out there and the modulation ``B`` drops well below that of the
    surrounding paint. The aliasing departures of dense fringes on a curved feature line,
    or a texture peak, leave ``B`` as it is around them. On the tuning parts, over the
    members' fused regions, the dirt and spits the filters had lost scored 0.02-0.11, the
    strong small false members on rolled lips and feature lines 0.4-0.95.

    Parameters
    ----------
    footprint : ndarray of shape (h, w), bool
        The member's footprint pixels, on a window around it.
    modulation : ndarray of shape (h, w), float
        ``B`` (grey levels) on the same window.
    region : ndarray of shape (h, w), bool
        Fringe region on the window; the surroundings are taken inside it only.
    ring_px : int
        Pixels within ``ring_px`` of the footprint (outside it) are its surroundings.

    Returns
    -------
    float
        ``min(B[footprint]) / median(B[surroundings])``; ``1.0`` when either is empty or
        the surroundings have no modulation (no evidence of a drop).
    """
    check_same_shape([footprint, modulation, region], ["footprint", "modulation", "region"])
    fp = np.asarray(footprint, bool)
    if not fp.any():
        return 1.0
    size = 2 * int(ring_px) + 1
    grown = cv2.dilate(fp.astype(np.uint8), np.ones((size, size), np.uint8)) > 0
    ring = grown & ~fp & np.asarray(region, bool)
    if not ring.any():
        return 1.0
    b = np.asarray(modulation, np.float32)
    around = float(np.median(b[ring]))
    if not around > 0:
        return 1.0
    return float(b[fp].min()) / around


def modulation_washouts(
    modulation: np.ndarray,
    inside: np.ndarray,
    *,
    sigma_px: float,
    max_ratio: float,
    extent_ratio: float,
    min_area_px: int,
    max_area_px: float,
    max_extent_px: float,
    fuse_px: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Compact places where the fringe modulation drops sharply below its local background.

    A local defect (dirt, a fish eye, spits, water spots) bends the surface so steeply that
    the rays one pixel collects spread over many screen points: the fringes wash out there
    and the modulation ``B`` falls well below that of the paint around it, on every side.
    The part's own shape (a dense feature-line band, a boss) changes the phase derivative
    smoothly; where its fringes get too dense for the pixels, ``B`` falls along the band
    (iso-frequency contours), not at a compact place.

    1. Local background of ``B``: a Gaussian-weighted mean over ``inside`` (a normalised
       convolution, so the boundary of ``inside`` does not bias it), re-estimated twice
       without the places at or below ``extent_ratio`` of the previous estimate (a washout
       does not lower its own background); fitted on blocks of about ``sigma_px / 3``
       px and interpolated to the pixels. ``relative = B / background``.
    2. Hysteresis, as for the pool: pixels at or below ``extent_ratio`` are the extent,
       fused by an elliptical dilation of radius ``fuse_px`` (a fish eye's dark ring may
       break into arcs); a fused group is a washout when it holds a seed pixel at or
       below ``max_ratio`` and its extent pixels pass the size filter (``min_area_px`` to
       ``max_area_px`` pixels, bounding-box diagonal at most ``max_extent_px``) and none
       of them lies on the rim of ``inside`` (a drop that reaches it may go on outside:
       the tip of a no-fringe area or cut-out reaching into the searched region). A drop
       of ``B`` along a band joins into one long extent group and fails the size filter.

    Parameters
    ----------
    modulation : ndarray of shape (h, w), float
        ``B`` (grey levels), pixel grid of a window.
    inside : ndarray of shape (h, w), bool
        Where to search and what the background is fitted over (e.g. the eroded inside of
        a shape residual).
    sigma_px : float
        Gaussian sigma (px) of the local background; well above a defect's radius.
    max_ratio : float
        Seed: ``relative`` at most this.
    extent_ratio : float
        Extent: ``relative`` at most this (``>= max_ratio``).
    min_area_px, max_area_px : int, float
        Extent pixels a washout has (the size filter's limits).
    max_extent_px : float
        Longest bounding-box diagonal (px) of a washout's extent pixels.
    fuse_px : int
        Radius (px) of the dilation fusing extent pixels into one group (0: none).

    Returns
    -------
    labels : ndarray of shape (h, w), int32
        0 where no washout, ``1 .. n`` on the extent pixels of washout ``i``.
    relative : ndarray of shape (h, w), float32
        ``B`` over its local background on ``inside``; 1 outside it.
    """
    b = check_image(modulation, "modulation").astype(np.float32, copy=False)
    m = check_image(np.asarray(inside), "inside").astype(bool)
    check_same_shape([b, m], ["modulation", "inside"])
    if not sigma_px > 0:
        raise ValueError(f"sigma_px: must be > 0, got {sigma_px!r}")
    if not 0.0 <= max_ratio <= extent_ratio:
        raise ValueError(
            f"max_ratio, extent_ratio: need 0 <= max_ratio <= extent_ratio, got "
            f"{max_ratio!r} and {extent_ratio!r}"
        )
    relative = np.ones(b.shape, np.float32)
    labels = np.zeros(b.shape, np.int32)
    if not m.any():
        return labels, relative
    # The background is smooth on the scale of sigma: it is fitted on a grid of ``step``
    # px blocks (about sigma / 3, a power of two; block means over ``inside``) and
    # interpolated back once, for a fraction of the work of full-resolution blurs.
    step = 1
    while step * 2 <= sigma_px / 3.0:
        step *= 2
    h, w = b.shape
    hs, ws = -(-h // step), -(-w // step)
    sigma_s = sigma_px / step
    size = 2 * int(np.ceil(3.0 * sigma_s)) + 1
    mf = m.astype(np.float32)

    def coarse(x: np.ndarray) -> np.ndarray:
        # block means (a last partial block is stretched a little: the same mapping is
        # used on the way back, so the background stays aligned with the pixels)
        return x if step == 1 else cv2.resize(x, (ws, hs), interpolation=cv2.INTER_AREA)

    def blur(x: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(x, (size, size), sigma_s, borderType=cv2.BORDER_CONSTANT)

    cover = coarse(mf)  # share of each block inside
    b_c = coarse(b * mf) / np.maximum(cover, np.float32(1e-6))  # block mean inside
    weights = cover
    for it in range(3):
        background = blur(b_c * weights) / np.maximum(blur(weights), np.float32(1e-6))
        if it < 2:
            weights = cover * (b_c > np.float32(extent_ratio) * background)
    if step > 1:
        background = cv2.resize(background, (w, h), interpolation=cv2.INTER_LINEAR)
    np.divide(b, np.maximum(background, np.float32(1e-6)), out=relative, where=m)
    extent = (m & (relative <= extent_ratio)).astype(np.uint8)
    seeds = m & (relative <= max_ratio)
    if not seeds.any():
        return labels, relative
    r = int(fuse_px)
    # the groups are looked for on the box around the extent only (the window may be a
    # whole feature-line band; its washed-out places are few)
    ex, ey, ew, eh = cv2.boundingRect(cv2.findNonZero(extent))
    ry0, ry1 = max(0, ey - r - 1), min(h, ey + eh + r + 1)
    rx0, rx1 = max(0, ex - r - 1), min(w, ex + ew + r + 1)
    box = (slice(ry0, ry1), slice(rx0, rx1))
    ext_b = extent[box]
    fused = (
        ext_b
        if r <= 0
        else cv2.dilate(ext_b, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    )
    n, groups, stats, _ = cv2.connectedComponentsWithStats(fused, connectivity=8)
    counts = np.bincount(groups[ext_b > 0], minlength=n)
    seeded = np.unique(groups[seeds[box]])
    # a drop that reaches the rim of ``inside`` may go on outside it (the tip of a
    # no-fringe area, a cut-out, the end of the fringe region): not known to be compact
    m8 = m.astype(np.uint8)
    rim = (m8 > 0) & (
        cv2.erode(m8, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0) == 0
    )
    open_groups = set(np.unique(groups[rim[box] & (ext_b > 0)]).tolist())
    out = labels[box]
    kept = 0
    for i in seeded[seeded > 0].tolist():
        if i in open_groups or not int(min_area_px) <= counts[i] <= max_area_px:
            continue
        bx, by, bw, bh = (int(v) for v in stats[i, :4])
        win = (slice(by, by + bh), slice(bx, bx + bw))
        own = (groups[win] == i) & (ext_b[win] > 0)
        ys, xs = np.nonzero(own)
        if float(np.hypot(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)) <= max_extent_px:
            kept += 1
            out[win][own] = kept
    return labels, relative
