"""The weld segmentation network as linesight's ``model`` segmenter, and the packaged model.

Per view (weld paper, Sec. 3): raw frame -> rectified weld-centred window
(:class:`inspection.weld.training.rectify.RectifiedRoi`: undistortion and ROI crop in one
``cv2.remap``) -> network at its processing scale (:func:`inspection.weld.nn.predict`) ->
class probabilities on the window -> resampled onto the raw pixel grid -> raw-size class
mask (argmax after the model card's per-class multipliers, :func:`class_decision`, then
the card's component filter, :func:`drop_weak_components`; 0 outside the window) and
confidence (the probability of that class), which
is what records-v1 ``masks/`` and the lifting stage take. With a depth head, the window's
relative depth is kept for the monocular branch (:func:`monocular_lifter`).

Processing scale: a checkpoint records the image width it was trained at
(``model_card.processing.reference_width``); images of another width are resized so that
the network sees the same millimetres per pixel (a 2592-px frame runs at half the scale of
a 1296-px one). Without ``--model``, :func:`load_weld_model` loads the packaged default
``linesight/models/weld-default.pt`` (see ``docs/training.md`` for how it was made).

Windows (they depend only on the calibration and the CAD), CAD hits of the windows and
loaded models are cached per process.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from inspection.weld.camera import Camera
from inspection.weld.lifting.raycast import CadSurface
from inspection.weld.monocular import (
    MonocularLifter,
    MonocularView,
    align_monocular_depth,
    align_monocular_depth_local,
    reliable_cad_weight,
)
from inspection.weld.nn import WeldNet, load_model, predict
from inspection.weld.training.geometry import (
    WindowHits,
    cast_window,
    scaled_shape,
    seam_proximity,
)
from inspection.weld.training.rectify import DEFAULT_ROI_MARGIN_MM, RectifiedRoi, rectified_roi

__all__ = [
    "capture_rois",
    "DEFAULT_MODEL_FILE",
    "SINGLE_VIEW_MODES",
    "CaptureSegmentation",
    "ModelLoadError",
    "ViewSegmentation",
    "WeldModel",
    "default_model_path",
    "load_weld_model",
    "monocular_lifter",
    "ComponentFilter",
    "class_decision",
    "decode_views",
    "drop_weak_components",
    "raw_class_decision",
    "segment_capture",
    "segment_views",
    "window_seam_prior",
    "station_rois",
]

#: File name of the packaged default checkpoint in ``linesight/models/``.
DEFAULT_MODEL_FILE = "weld-default.pt"
#: ``[weld] single_view`` values: how non-triangulated defect points are lifted.
SINGLE_VIEW_MODES = ("ray_cast", "monocular")
#: Keys of the ``[weld.monocular]`` settings table and their defaults.
MONOCULAR_DEFAULTS: dict[str, Any] = {
    "fuse_ray_cast": True,
    "max_incidence_deg": 80.0,
    "min_confidence": 0.0,
    "anchor_max_incidence_deg": 60.0,
    "anchor_min_background": 0.9,
    "huber_mm": 0.5,
    "alignment": "local",
    "radius_px": 16,
}

_MODELS: dict[tuple[str, int, int], WeldModel] = {}
_ROIS: dict[tuple[Any, ...], RectifiedRoi] = {}
_HITS: dict[tuple[Any, ...], WindowHits] = {}
_PRIORS: dict[tuple[Any, ...], tuple[CadSurface, np.ndarray]] = {}
_MAX_CACHE = 16


class ModelLoadError(ValueError):
    """A weld model checkpoint that cannot be read or is not a weld network."""


@dataclass(frozen=True)
class ComponentFilter:
    """Per-class rule that drops weak defect components after the class decision.

    A predicted component (8-connected, one defect class, as metrics-v1 counts them) is
    kept when it has at least ``min_area_px[c]`` pixels and its highest probability of
    class ``c`` is at least ``min_peak[c]``; otherwise its pixels become background.
    Index 0 (background) is unused. The areas are raw pixels of a frame at the model's
    reference width; :func:`segment_views` scales them by the square of the width ratio.

    Attributes
    ----------
    min_area_px : (float, float, float)
    min_peak : (float, float, float)
    """

    min_area_px: tuple[float, float, float] = (0.0, 0.0, 0.0)
    min_peak: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def active(self) -> bool:
        return any(v > 0 for v in self.min_area_px[1:]) or any(v > 0 for v in self.min_peak[1:])

    def scaled(self, area_factor: float) -> ComponentFilter:
        """The same rule for a frame with ``area_factor`` times as many pixels per mm^2."""
        return ComponentFilter(
            tuple(float(a) * float(area_factor) for a in self.min_area_px),  # type: ignore[arg-type]
            self.min_peak,
        )

    def to_card(self) -> dict[str, list[float]]:
        return {
            "min_component_px": list(self.min_area_px),
            "min_component_peak": list(self.min_peak),
        }


def default_model_path() -> Path:
    """Path of the packaged default checkpoint (``linesight/models/weld-default.pt``)."""
    return Path(str(resources.files("linesight.models").joinpath(DEFAULT_MODEL_FILE)))


@dataclass(frozen=True, eq=False)
class WeldModel:
    """A loaded weld network with its model card.

    Attributes
    ----------
    network : WeldNet
        In eval mode.
    path : Path
        The checkpoint it came from.
    card : dict
        The checkpoint's model card (plain values).
    """

    network: WeldNet
    path: Path
    card: dict[str, Any]

    @property
    def tag(self) -> str:
        """Model tag for records' ``model_version``: the card's ``version``."""
        version = self.card.get("version")
        if version:
            return str(version)
        digest = hashlib.sha256(self.path.read_bytes()).hexdigest()[:10]
        return f"weld-net-{digest}"

    @property
    def reference_width(self) -> int | None:
        """Image width (px) the network was trained at; None when the card does not say."""
        value = (self.card.get("processing") or {}).get("reference_width")
        return None if value is None else int(value)

    @property
    def roi_margin_mm(self) -> float:
        """Margin of the weld window around the beads the model was trained with."""
        return float(
            (self.card.get("processing") or {}).get("roi_margin_mm", DEFAULT_ROI_MARGIN_MM)
        )

    @property
    def class_multipliers(self) -> tuple[float, float, float]:
        """Per-class factors on the probabilities before the argmax (the card's
        ``decision.class_multipliers``, tuned on held-out captures; 1, 1, 1 without)."""
        values = (self.card.get("decision") or {}).get("class_multipliers") or (1.0, 1.0, 1.0)
        return tuple(float(v) for v in values)  # type: ignore[return-value]

    @property
    def component_filter(self) -> ComponentFilter:
        """The card's ``decision.min_component_px`` / ``min_component_peak`` (tuned with
        the multipliers; no filter when the card has none)."""
        decision = self.card.get("decision") or {}
        area = decision.get("min_component_px") or (0.0, 0.0, 0.0)
        peak = decision.get("min_component_peak") or (0.0, 0.0, 0.0)
        return ComponentFilter(
            tuple(float(v) for v in area),  # type: ignore[arg-type]
            tuple(float(v) for v in peak),  # type: ignore[arg-type]
        )

    def component_filter_for(self, image_width: int) -> ComponentFilter:
        """:attr:`component_filter` with its areas scaled to a frame ``image_width`` px wide."""
        rule = self.component_filter
        if self.reference_width and rule.active:
            rule = rule.scaled((float(image_width) / self.reference_width) ** 2)
        return rule

    def processing_scale(self, image_width: int) -> float:
        """Resize factor of a window of a ``image_width``-px frame before the network:
        ``input_scale * reference_width / image_width``, at most 1."""
        scale = float(self.network.input_scale)
        if self.reference_width:
            scale *= self.reference_width / float(image_width)
        return float(min(1.0, max(scale, 1e-3)))


def load_weld_model(path: Path | str | None = None) -> WeldModel:
    """Load a weld checkpoint (``torch.load(weights_only=True)``), cached per file version.

    Parameters
    ----------
    path : path, optional
        A checkpoint written by ``linesight train`` (``MODEL_DIR/model.pt``). Default: the
        packaged model (:func:`default_model_path`).

    Raises
    ------
    ModelLoadError
        The file is missing, not a torch checkpoint, or not a weld network; the message
        names the file.
    """
    p = default_model_path() if path is None else Path(path)
    try:
        st = p.stat()
    except OSError:
        where = "the packaged default model" if path is None else "model checkpoint"
        raise ModelLoadError(f"{p}: no such {where}") from None
    key = (str(p.resolve()), st.st_mtime_ns, st.st_size)
    cached = _MODELS.get(key)
    if cached is not None:
        return cached
    try:
        state = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a bad file
        raise ModelLoadError(
            f"{p}: not a readable torch checkpoint ({type(exc).__name__}: {exc})"
        ) from None
    try:
        network = load_model(state)
    except ValueError as exc:
        raise ModelLoadError(f"{p}: {exc}") from None
    model = WeldModel(network, p, dict(state.get("model_card") or {}))
    if len(_MODELS) >= 4:
        _MODELS.pop(next(iter(_MODELS)))
    _MODELS[key] = model
    return model


def _camera_key(camera: Camera) -> tuple[Any, ...]:
    return (
        camera.name,
        tuple(camera.image_size),
        camera.K.tobytes(),
        camera.dist.tobytes(),
        camera.R.tobytes(),
        camera.t.tobytes(),
    )


def _put(cache: dict, key: tuple[Any, ...], value: Any) -> Any:
    if len(cache) >= _MAX_CACHE:
        cache.pop(next(iter(cache)))
    cache[key] = value
    return value


def station_rois(
    cameras: Mapping[str, Camera],
    seams_mm: Sequence[Any],
    widths_mm: Sequence[float],
    *,
    margin_mm: float = DEFAULT_ROI_MARGIN_MM,
) -> dict[str, RectifiedRoi]:
    """The rectified weld window of each camera, cached per camera and CAD seams.

    Parameters
    ----------
    cameras : mapping of name -> Camera
    seams_mm : sequence of (k, 3) float
        CAD weld seam centre lines (archive-v1 ``weld_seams``).
    widths_mm : sequence of float
    margin_mm : float
    """
    seam_key = hashlib.sha256(
        b"".join(np.asarray(s, dtype=np.float64).tobytes() for s in seams_mm)
        + np.asarray(widths_mm, dtype=np.float64).tobytes()
    ).hexdigest()
    out = {}
    for name, cam in cameras.items():
        key = (_camera_key(cam), seam_key, float(margin_mm))
        roi = _ROIS.get(key)
        if roi is None:
            roi = _put(
                _ROIS, key, rectified_roi(cam, seams_mm, widths_mm=widths_mm, margin_mm=margin_mm)
            )
        out[name] = roi
    return out


@dataclass(frozen=True, eq=False)
class ViewSegmentation:
    """The network's output for one view.

    Attributes
    ----------
    camera : str
    mask : ndarray of shape (H, W), uint8
        Raw-pixel class mask: 0 background, 1 scratch, 2 missing weld (0 outside the window).
    confidence : ndarray of shape (H, W), float32
        Probability of the mask's class at each raw pixel (1 outside the window).
    roi : RectifiedRoi
        The window the network saw.
    window_proba : ndarray of shape (3, h, w), float32
        Class probabilities on the window (full window resolution).
    window_depth : ndarray of shape (h, w), float32, or None
        Relative depth on the window (None without a depth head).
    """

    camera: str
    mask: np.ndarray
    confidence: np.ndarray
    roi: RectifiedRoi
    window_proba: np.ndarray
    window_depth: np.ndarray | None


def window_seam_prior(roi: RectifiedRoi, surface: CadSurface, scale: float) -> np.ndarray:
    """The CAD seam prior of a weld window on the network's input grid (``scale`` of the
    window), :func:`inspection.weld.training.geometry.seam_proximity` of the window's CAD
    hits; cached per camera, window, scale and CAD (it depends on nothing else).

    Returns
    -------
    ndarray of shape scaled_shape(roi.shape, scale), float32 in [0, 1]
    """
    shape = scaled_shape(roi.shape, scale)
    key = (_camera_key(roi.camera), roi.x0, roi.y0, roi.width, roi.height, shape, id(surface))
    entry = _PRIORS.get(key)
    if entry is None:  # the entry holds the surface, so its id is not reused while cached
        hits = _window_hits(roi, surface, shape)
        prior = seam_proximity(hits, [seam.polyline_mm for seam in surface.seams])
        entry = _put(_PRIORS, key, (surface, prior))
    return entry[1]


def segment_views(
    model: WeldModel,
    images: Mapping[str, np.ndarray],
    rois: Mapping[str, RectifiedRoi],
    *,
    surface: CadSurface | None = None,
) -> dict[str, ViewSegmentation]:
    """Segment the raw views of one capture.

    Parameters
    ----------
    model : WeldModel
    images : mapping of camera -> ndarray of shape (H, W, 3), uint8, RGB
        Raw frames at each camera's calibrated size.
    rois : mapping of camera -> RectifiedRoi
        :func:`station_rois` of the capture's cameras.
    surface : CadSurface, optional
        The capture's nominal CAD; needed by a network that takes the CAD seam prior
        (``prior_channels > 0``, :func:`window_seam_prior`), ignored otherwise.

    Returns
    -------
    dict of camera -> ViewSegmentation

    Raises
    ------
    ValueError
        The network takes the seam prior and no ``surface`` is given.
    """
    names = list(images)
    for name in names:
        if name not in rois:
            raise KeyError(f"no weld window for camera {name!r}; windows: {sorted(rois)}")
    with_prior = model.network.prior_channels > 0
    if with_prior and surface is None:
        raise ValueError(
            f"model {model.tag} takes the CAD seam prior: segment_views needs the capture's surface"
        )
    windows = {name: rois[name].rectify(images[name]) for name in names}
    by_scale: dict[float, list[str]] = {}
    for name in names:
        by_scale.setdefault(model.processing_scale(rois[name].camera.width), []).append(name)
    out = {}
    for scale, group in by_scale.items():
        priors = (
            [window_seam_prior(rois[n], surface, scale) for n in group]  # type: ignore[arg-type]
            if with_prior
            else None
        )
        preds = predict(model.network, [windows[n] for n in group], scale=scale, priors=priors)
        for name, pred in zip(group, preds, strict=True):
            roi = rois[name]
            mask, confidence = raw_class_decision(
                roi,
                pred.proba,
                model.class_multipliers,
                components=model.component_filter_for(roi.camera.width),
            )
            out[name] = ViewSegmentation(name, mask, confidence, roi, pred.proba, pred.depth)
    return out


def raw_class_decision(
    roi: RectifiedRoi,
    proba: np.ndarray,
    multipliers: Sequence[float],
    *,
    components: ComponentFilter | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`class_decision` of the window's probabilities resampled to raw pixels, then
    :func:`drop_weak_components` when ``components`` is given and active.

    Decided inside the window's raw box only: every raw pixel outside it has the fill
    probabilities (1, 0, 0), so background with confidence 1, which is written directly.
    """
    fill = (1.0,) + (0.0,) * (proba.shape[0] - 1)
    box_proba = roi.to_raw_box(proba, fill=fill)
    box_mask, box_conf = class_decision(box_proba, multipliers)
    if components is not None and components.active:
        box_mask, box_conf = drop_weak_components(box_mask, box_conf, box_proba, components)
    w, h = roi.camera.image_size
    mask = np.zeros((h, w), np.uint8)
    confidence = np.ones((h, w), np.float32)
    bx0, by0, bx1, by1 = roi.raw_box
    mask[by0 : by1 + 1, bx0 : bx1 + 1] = box_mask
    confidence[by0 : by1 + 1, bx0 : bx1 + 1] = box_conf
    return mask, confidence


def class_decision(
    proba: np.ndarray, multipliers: Sequence[float] = (1.0, 1.0, 1.0)
) -> tuple[np.ndarray, np.ndarray]:
    """Class mask and confidence from class probabilities.

    The class with the largest ``multiplier * probability`` wins. Multipliers undo the
    bias that class-weighted training puts into the probabilities (a weight ``w_c``
    multiplies the odds of class c by about ``w_c``) and are tuned on held-out captures
    (:func:`linesight.training.tune_decision`, with the component filter).

    Parameters
    ----------
    proba : ndarray of shape (3, H, W), float32
    multipliers : sequence of 3 float > 0

    Returns
    -------
    mask : ndarray of shape (H, W), uint8
    confidence : ndarray of shape (H, W), float32
        The (unscaled) probability of the chosen class.
    """
    m = np.asarray(multipliers, dtype=np.float32)
    if m.shape != (proba.shape[0],) or not np.all(m > 0):
        raise ValueError(
            f"multipliers must be {proba.shape[0]} positive numbers, got {list(multipliers)}"
        )
    p = np.asarray(proba, dtype=np.float32)
    # argmax of m_c * p_c, the first class winning ties, one class at a time: about 5x
    # faster than argmax + take_along_axis on a 5-Mpx frame (no (C, H, W) temporaries).
    best = p[0] * m[0]
    mask = np.zeros(p.shape[1:], np.uint8)
    confidence = p[0].copy()
    for c in range(1, p.shape[0]):
        score = p[c] * m[c]
        win = score > best
        np.copyto(best, score, where=win)
        mask[win] = c
        np.copyto(confidence, p[c], where=win)
    return mask, confidence


def _window_hits(roi: RectifiedRoi, surface: CadSurface, shape: tuple[int, int]) -> WindowHits:
    key = (_camera_key(roi.camera), roi.x0, roi.y0, roi.width, roi.height, shape, id(surface))
    hits = _HITS.get(key)
    if hits is None:
        hits = _put(_HITS, key, cast_window(roi, surface, shape=shape))
    return hits


def monocular_lifter(
    segmentation: Mapping[str, ViewSegmentation],
    surface: CadSurface,
    *,
    scale: float = 0.25,
    options: Mapping[str, Any] | None = None,
) -> MonocularLifter:
    """The monocular single-view lifter of one capture (see :mod:`inspection.weld.monocular`).

    Each view's relative depth is aligned (scale and shift) to the nominal CAD's ray-cast
    depth on a coarse grid of its window (``scale`` of the window; the fit needs no more),
    on pixels where that depth is reliable and the network sees background: per image
    (``alignment = "image"``, the paper's recipe) or, by default, in a neighbourhood of
    ``radius_px`` grid pixels around every pixel (``"local"``): the depth head is trained
    on crops, scale-and-shift invariant per crop, so it is only locally affine to the
    true depth (measured with one map per image: median errors of 2.5-4 mm).

    Parameters
    ----------
    segmentation : mapping of camera -> ViewSegmentation
        With ``window_depth`` (a model with a depth head).
    surface : CadSurface
        Nominal CAD of the capture.
    scale : float
        Grid of the alignment, relative to the window.
    options : mapping, optional
        ``[weld.monocular]`` settings (:data:`MONOCULAR_DEFAULTS`); unknown keys are an
        error listing the valid ones.

    Raises
    ------
    ValueError
        A view without depth, or unknown options.
    """
    opts = dict(MONOCULAR_DEFAULTS)
    unknown = sorted(set(options or {}) - set(MONOCULAR_DEFAULTS))
    if unknown:
        raise ValueError(
            f"unknown weld.monocular settings {unknown}; valid: {sorted(MONOCULAR_DEFAULTS)}"
        )
    opts.update(options or {})
    views = {}
    for name, seg in segmentation.items():
        if seg.window_depth is None:
            raise ValueError(
                f"view {name!r}: the model has no depth head, so [weld] single_view = "
                "'monocular' cannot run; use 'ray_cast' or a model trained with depth"
            )
        roi = seg.roi
        shape = scaled_shape(roi.shape, scale)
        hits = _window_hits(roi, surface, shape)
        size = (shape[1], shape[0])
        pred = cv2.resize(seg.window_depth, size, interpolation=cv2.INTER_AREA)
        background = cv2.resize(seg.window_proba[0], size, interpolation=cv2.INTER_AREA)
        weight = reliable_cad_weight(
            hits.depth_mm,
            hits.cos_incidence,
            background,
            max_incidence_deg=float(opts["anchor_max_incidence_deg"]),
            min_background=float(opts["anchor_min_background"]),
        )
        full_size = (roi.width, roi.height)
        if opts["alignment"] == "image":
            fit = align_monocular_depth(
                pred, hits.depth_mm, weight, huber_mm=float(opts["huber_mm"])
            )
            depth = (
                fit.scale * seg.window_depth + fit.shift
                if fit.valid
                else np.full(roi.shape, np.nan)
            )
            sigma = np.full(roi.shape, fit.sigma_mm if fit.valid else np.nan, np.float32)
        elif opts["alignment"] == "local":
            loc = align_monocular_depth_local(
                pred, hits.depth_mm, weight, radius_px=int(opts["radius_px"])
            )
            up = {
                k: cv2.resize(np.nan_to_num(v), full_size, interpolation=cv2.INTER_LINEAR)
                for k, v in (("scale", loc.scale), ("shift", loc.shift), ("sigma", loc.sigma_mm))
            }
            valid = (
                cv2.resize(loc.valid.astype(np.uint8), full_size, interpolation=cv2.INTER_NEAREST)
                > 0
            )
            depth = np.where(valid, up["scale"] * seg.window_depth + up["shift"], np.nan)
            sigma = np.where(valid, up["sigma"], np.nan)
        else:
            raise ValueError(
                f"unknown weld.monocular alignment {opts['alignment']!r}; valid: 'image', 'local'"
            )
        views[name] = MonocularView(
            roi.camera,
            roi.roi_camera,
            (float(roi.x0), float(roi.y0)),
            np.asarray(depth, dtype=np.float32),
            np.asarray(sigma, dtype=np.float32),
            seg.window_proba.max(axis=0),
        )
    return MonocularLifter(
        views,
        fuse_ray_cast=bool(opts["fuse_ray_cast"]),
        max_incidence_deg=float(opts["max_incidence_deg"]),
        min_confidence=float(opts["min_confidence"]),
    )


@dataclass(frozen=True, eq=False)
class CaptureSegmentation:
    """The network's output for every view of one capture.

    Attributes
    ----------
    model : WeldModel
    views : dict of camera -> ViewSegmentation
    images : dict of camera -> (H, W, 3) uint8
        The decoded raw frames the network ran on (RGB), so later stages (the lifting's
        CAD alignment) need not decode them again.
    """

    model: WeldModel
    views: dict[str, ViewSegmentation]
    images: dict[str, np.ndarray] = field(default_factory=dict)

    def outputs(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per camera ``(mask, confidence)``: the weld inspector's ``SegmenterOutput``."""
        return {name: (v.mask, v.confidence) for name, v in self.views.items()}

    def single_view_lifter(
        self, surface: CadSurface, weld_settings: Mapping[str, Any]
    ) -> MonocularLifter | None:
        """The lifting stage's single-view hook chosen by ``[weld] single_view``.

        ``"ray_cast"`` (default) returns None (the lifting stage's own
        :class:`~inspection.weld.lifting.pipeline.RayCastLifter`); ``"monocular"`` returns
        :func:`monocular_lifter` with the ``[weld.monocular]`` options.

        Raises
        ------
        ValueError
            An unknown mode or option.
        """
        mode = str(weld_settings.get("single_view", "ray_cast"))
        if mode not in SINGLE_VIEW_MODES:
            raise ValueError(
                f"unknown [weld] single_view {mode!r}; valid: {list(SINGLE_VIEW_MODES)}"
            )
        if mode == "ray_cast":
            return None
        return monocular_lifter(self.views, surface, options=weld_settings.get("monocular"))


def drop_weak_components(
    mask: np.ndarray, confidence: np.ndarray, proba: np.ndarray, rule: ComponentFilter
) -> tuple[np.ndarray, np.ndarray]:
    """Turn the weak defect components of a class mask into background (:class:`ComponentFilter`).

    Parameters
    ----------
    mask : ndarray of shape (H, W), uint8
        :func:`class_decision` output (0 background, 1 scratch, 2 missing weld).
    confidence : ndarray of shape (H, W), float32
    proba : ndarray of shape (3, H, W), float
        The probabilities the mask was decided from.
    rule : ComponentFilter

    Returns
    -------
    mask, confidence : new arrays
        Dropped pixels are 0 with confidence ``proba[0]``.

    Notes
    -----
    Components are OpenCV's 8-connected ``connectedComponentsWithStats`` (the metrics-v1
    definition of a defect); the peak is taken over the component's pixels only.
    """
    if proba.shape[1:] != mask.shape or confidence.shape != mask.shape:
        raise ValueError(
            f"mask {mask.shape}, confidence {confidence.shape} and proba {proba.shape} "
            "must share (H, W)"
        )
    out_mask, out_conf = mask.copy(), confidence.copy()
    for c in range(1, proba.shape[0]):
        min_area, min_peak = float(rule.min_area_px[c]), float(rule.min_peak[c])
        if min_area <= 0 and min_peak <= 0:
            continue
        selected = mask == c
        rows_in, cols_in = (
            np.flatnonzero(selected.any(axis=1)),
            np.flatnonzero(selected.any(axis=0)),
        )
        if len(rows_in) == 0:
            continue
        # Work on the bounding box of the class's pixels (a few percent of a 5-Mpx frame).
        box = np.s_[rows_in[0] : rows_in[-1] + 1, cols_in[0] : cols_in[-1] + 1]
        sub = np.ascontiguousarray(selected[box])
        n, comp, stats, _ = cv2.connectedComponentsWithStats(sub.view(np.uint8), connectivity=8)
        weak = stats[:, cv2.CC_STAT_AREA] < min_area
        if min_peak > 0:  # only the class's pixels are visited
            rows, cols = np.nonzero(sub)
            peak = np.zeros(n, np.float32)
            np.maximum.at(peak, comp[rows, cols], np.asarray(proba[c][box], np.float32)[rows, cols])
            weak |= peak < min_peak
        weak[0] = False
        if not weak.any():
            continue
        drop = weak[comp]
        out_mask[box][drop] = 0
        out_conf[box][drop] = proba[0][box][drop]
    return out_mask, out_conf


def decode_views(capture: Any) -> dict[str, np.ndarray]:
    """Every raw frame of a weld capture (``capture.view_image``), decoded concurrently.

    OpenCV's PNG decoder releases the GIL, so the two 5-Mpx views of a module take the time
    of one on two cores. Errors are the reader's (:class:`CaptureInputError` naming the file).
    """
    names = list(capture.cameras)
    if len(names) < 2:
        return {name: capture.view_image(name) for name in names}
    with ThreadPoolExecutor(len(names)) as pool:
        return dict(zip(names, pool.map(capture.view_image, names), strict=True))


def segment_capture(
    capture: Any, model_path: Path | str | None = None, *, surface: CadSurface | None = None
) -> CaptureSegmentation:
    """Segment every view of a weld capture (the I/O edge: decodes its images).

    Parameters
    ----------
    capture : inspection.io.archive.Capture
        A complete ``dual_view_weld`` capture.
    model_path : path, optional
        Checkpoint (``--model``); default the packaged model.
    surface : CadSurface, optional
        The capture's CAD (the weld inspector's cached one); built from ``capture.cad``
        when the network needs it (the CAD seam prior) and none is given.

    Raises
    ------
    ModelLoadError
    inspection.io.archive.CaptureInputError
        An image cannot be read.
    ValueError
        No CAD seam projects into a camera.
    """
    model = load_weld_model(model_path)
    images = decode_views(capture)
    if surface is None and model.network.prior_channels:
        surface = CadSurface.from_cad_model(capture.cad)
    return CaptureSegmentation(
        model,
        segment_views(model, images, capture_rois(model, capture), surface=surface),
        images,
    )


def capture_rois(model: WeldModel, capture: Any) -> dict[str, RectifiedRoi]:
    """The model's rectified weld window of every camera of a capture (:func:`station_rois`
    with the capture's calibration, its CAD seams and ``model.roi_margin_mm``).

    Raises
    ------
    ValueError
        The calibration lacks one of the capture's cameras, or no CAD seam projects into a
        camera.
    """
    calibration = capture.calibration
    cameras = {}
    for name in capture.cameras:
        if name not in calibration.cameras:
            raise ValueError(
                f"capture {capture.capture_id}: calibration {calibration.calibration_id} has no camera {name!r}"
            )
        cameras[name] = Camera.from_calibration(name, calibration.cameras[name])
    seams = capture.cad.info.weld_seams
    return station_rois(
        cameras,
        [np.asarray(s.polyline_mm, dtype=np.float64) for s in seams],
        [float(s.width_mm) for s in seams],
        margin_mm=model.roi_margin_mm,
    )
