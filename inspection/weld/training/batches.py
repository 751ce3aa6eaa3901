"""Training samples and batch assembly: paired crops of the two views with their CAD
correspondence, labels and depth, as :class:`inspection.weld.nn.SegmentationBatch`.

A :class:`TrainingSample` is one capture: for each camera its rectified window at the
network's processing scale (RGB, class labels, depth). A :class:`PairGeometry` holds what
only the calibration and the CAD decide: the correspondence grids and mutual visibility in
both directions at the same scale. Captures of one (calibration, CAD) share one geometry.

Training runs on fixed-size crops so that a batch stacks and the loss sees defect pixels
often (defects cover < 1 % of a weld ROI). :func:`crop_pair` draws one crop pair:

1. an *anchor* view (random) and a crop centre in it -- a defect pixel with probability
   ``defect_bias`` when the view has one, else uniform;
2. the other view's crop is centred on where the anchor crop's mutually visible pixels
   land through the CAD (uniform when none is visible), so the two crops show the same
   part of the module and Eq. (4) has pixels to compare;
3. roles are random: view A (whose prediction is warped) and view B (where the KL is
   evaluated) swap, so both views get the cross-view term and the depth loss;
4. the B -> A grid is cut to B's crop and re-expressed in A's crop (points outside A's
   crop drop out of the visible set).

Crops that reach past a window are padded (replicated pixels, ignored labels, no depth,
not visible). Photometric jitter (a per-view gain and offset) is applied per crop. Where the
geometry carries prior maps (the CAD seam prior), each view's map is cropped with its image
and appended as a fourth channel, without jitter.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from inspection.weld.nn.losses import IGNORE_INDEX
from inspection.weld.nn.train_loops import SegmentationBatch
from inspection.weld.training.geometry import CrossViewCorrespondence

__all__ = [
    "PairGeometry",
    "TrainingSample",
    "TrainingView",
    "crop_pair",
    "epoch_batches",
]


@dataclass(frozen=True, eq=False)
class TrainingView:
    """One view of a training capture at the network's processing scale.

    Attributes
    ----------
    image : ndarray of shape (h, w, 3), uint8, RGB
        Rectified weld window.
    labels : ndarray of shape (h, w), uint8
        0 background, 1 scratch, 2 missing weld, 255 ignored (outside the raw image).
    depth_mm : ndarray of shape (h, w), float32
        Camera-frame depth target; NaN where unknown.
    """

    image: np.ndarray
    labels: np.ndarray
    depth_mm: np.ndarray

    def __post_init__(self) -> None:
        h, w = self.labels.shape
        if self.image.shape != (h, w, 3) or self.image.dtype != np.uint8:
            raise ValueError(
                f"image must be ({h}, {w}, 3) uint8 like the labels, got {self.image.shape} {self.image.dtype}"
            )
        if self.labels.dtype != np.uint8:
            raise ValueError(f"labels must be uint8, got {self.labels.dtype}")
        if self.depth_mm.shape != (h, w):
            raise ValueError(f"depth_mm must be ({h}, {w}), got {self.depth_mm.shape}")

    @property
    def defective(self) -> bool:
        """Any scratch or missing-weld pixel."""
        return bool(np.any((self.labels == 1) | (self.labels == 2)))


@dataclass(frozen=True, eq=False)
class TrainingSample:
    """One capture (real or synthetic) for training.

    Attributes
    ----------
    capture_id : str
    geometry : str
        Key of its :class:`PairGeometry` (one per calibration and CAD).
    views : dict of camera -> TrainingView
    synthetic : bool
        Synthetic defects were painted into this copy.
    """

    capture_id: str
    geometry: str
    views: Mapping[str, TrainingView]
    synthetic: bool = False

    @property
    def defective(self) -> bool:
        return any(v.defective for v in self.views.values())


@dataclass(frozen=True, eq=False)
class PairGeometry:
    """Correspondence of the two views of a station, at the network's processing scale.

    Attributes
    ----------
    cameras : (str, str)
    correspondences : dict of (source, target) -> CrossViewCorrespondence
        Both directions.
    priors : dict of camera -> ndarray of shape (h, w), float32, optional
        Per-view prior map in [0, 1] at the same scale (the CAD seam prior,
        :func:`~inspection.weld.training.geometry.seam_proximity`), given to the network
        as an extra input channel; empty for an RGB-only network.
    """

    cameras: tuple[str, str]
    correspondences: Mapping[tuple[str, str], CrossViewCorrespondence]
    priors: Mapping[str, np.ndarray] = field(default_factory=dict)

    def grid(self, source: str, target: str) -> CrossViewCorrespondence:
        try:
            return self.correspondences[(source, target)]
        except KeyError:
            raise KeyError(
                f"no correspondence {source!r} -> {target!r}; have {sorted(self.correspondences)}"
            ) from None


def _window(arr: np.ndarray, y0: int, x0: int, h: int, w: int, fill) -> np.ndarray:
    """``arr[y0:y0+h, x0:x0+w]``, padded with ``fill`` where it reaches past the array."""
    H, W = arr.shape[:2]
    out = np.full((h, w, *arr.shape[2:]), fill, dtype=arr.dtype)
    ys, ye = max(0, y0), min(H, y0 + h)
    xs, xe = max(0, x0), min(W, x0 + w)
    if ys < ye and xs < xe:
        out[ys - y0 : ye - y0, xs - x0 : xe - x0] = arr[ys:ye, xs:xe]
    return out


def _image_window(img: np.ndarray, y0: int, x0: int, h: int, w: int) -> np.ndarray:
    """Crop with replicated edge pixels (not black) where the crop reaches past the image."""
    H, W = img.shape[:2]
    rows = np.clip(np.arange(y0, y0 + h), 0, H - 1)
    cols = np.clip(np.arange(x0, x0 + w), 0, W - 1)
    return img[rows[:, None], cols[None, :]]


def _centre(labels: np.ndarray, rng: np.random.Generator, defect_bias: float) -> tuple[int, int]:
    """A crop centre: a defect pixel (class chosen uniformly among those present) with
    probability ``defect_bias``, else a uniform pixel."""
    h, w = labels.shape
    if rng.random() < defect_bias:
        present = [c for c in (1, 2) if np.any(labels == c)]
        if present:
            cls = present[int(rng.integers(len(present)))]
            rows, cols = np.nonzero(labels == cls)
            k = int(rng.integers(len(rows)))
            return int(rows[k]), int(cols[k])
    return int(rng.integers(h)), int(rng.integers(w))


def _corner(
    centre: tuple[int, int], crop: tuple[int, int], shape: tuple[int, int], rng
) -> tuple[int, int]:
    """Top-left of a crop around ``centre`` (jittered by a quarter crop), kept inside when it fits."""
    (cy, cx), (ch, cw), (H, W) = centre, crop, shape
    y0 = cy - ch // 2 + int(rng.integers(-(ch // 4), ch // 4 + 1))
    x0 = cx - cw // 2 + int(rng.integers(-(cw // 4), cw // 4 + 1))
    y0 = int(np.clip(y0, 0, H - ch)) if ch <= H else (H - ch) // 2
    x0 = int(np.clip(x0, 0, W - cw)) if cw <= W else (W - cw) // 2
    return y0, x0


def _grid_pixels(grid: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """grid_sample coordinates -> pixel coordinates (u, v) of an image of ``shape``."""
    h, w = shape
    return np.stack(
        [((grid[..., 0] + 1.0) * w - 1.0) / 2.0, ((grid[..., 1] + 1.0) * h - 1.0) / 2.0], -1
    )


def _to_tensor(image: np.ndarray, jitter: float, rng: np.random.Generator) -> torch.Tensor:
    x = image.astype(np.float32) / np.float32(255.0)
    if jitter > 0:
        gain = np.float32(rng.uniform(1.0 - jitter, 1.0 + jitter))
        offset = np.float32(rng.uniform(-0.5 * jitter, 0.5 * jitter))
        x = np.clip(x * gain + offset, 0.0, 1.0)
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))


def crop_pair(
    sample: TrainingSample,
    geometry: PairGeometry,
    rng: np.random.Generator,
    *,
    crop: tuple[int, int] = (128, 256),
    defect_bias: float = 0.6,
    jitter: float = 0.08,
    swap: bool = True,
) -> dict[str, torch.Tensor]:
    """One paired crop of a capture's two views (see the module docstring).

    Parameters
    ----------
    sample : TrainingSample
    geometry : PairGeometry
        The sample's geometry (same processing scale as its views).
    rng : numpy.random.Generator
    crop : (rows, cols)
        Crop size at the processing scale, the same for both views.
    defect_bias : float in [0, 1]
        Probability of centring the anchor crop on a defect pixel (when there is one).
    jitter : float
        Photometric jitter: gain in ``1 +- jitter``, offset in ``+- jitter / 2``.
    swap : bool
        Randomly swap the roles of the two views (else A = ``geometry.cameras[0]``).

    Returns
    -------
    dict of str -> Tensor
        The fields of one :class:`~inspection.weld.nn.SegmentationBatch` item without the
        batch dimension: ``image`` (3, h, w; 4 with a prior map, see
        :class:`PairGeometry`), ``mask`` (h, w) int64, ``image_b``,
        ``mask_b``, ``grid_b_to_a`` (h, w, 2), ``visible_b`` (h, w) bool, ``depth``
        (1, h, w) float32 (0 where unknown), ``depth_mask`` (1, h, w) bool.
    """
    cam_a, cam_b = geometry.cameras
    if swap and rng.random() < 0.5:
        cam_a, cam_b = cam_b, cam_a
    for cam in (cam_a, cam_b):
        if cam not in sample.views:
            raise KeyError(f"sample {sample.capture_id} has no view {cam!r}")
    va, vb = sample.views[cam_a], sample.views[cam_b]
    ch, cw = crop
    anchor_is_a = rng.random() < 0.5
    anchor, other = (va, vb) if anchor_is_a else (vb, va)
    a_name, o_name = (cam_a, cam_b) if anchor_is_a else (cam_b, cam_a)
    ay0, ax0 = _corner(_centre(anchor.labels, rng, defect_bias), crop, anchor.labels.shape, rng)
    corr = geometry.grid(a_name, o_name)
    if corr.visible.shape != anchor.labels.shape:
        raise ValueError(
            f"geometry grid {a_name}->{o_name} is {corr.visible.shape}, the view is "
            f"{anchor.labels.shape}: build them at the same processing scale"
        )
    vis = _window(corr.visible, ay0, ax0, ch, cw, False)
    if vis.any():
        px = _grid_pixels(_window(corr.grid, ay0, ax0, ch, cw, 2.0)[vis], other.labels.shape)
        centre = (int(round(np.median(px[:, 1]))), int(round(np.median(px[:, 0]))))
    else:
        centre = _centre(other.labels, rng, defect_bias)
    oy0, ox0 = _corner(centre, crop, other.labels.shape, rng)
    (ya0, xa0), (yb0, xb0) = ((ay0, ax0), (oy0, ox0)) if anchor_is_a else ((oy0, ox0), (ay0, ax0))

    corr_ba = geometry.grid(cam_b, cam_a)
    grid = _window(corr_ba.grid, yb0, xb0, ch, cw, 2.0)
    visible = _window(corr_ba.visible, yb0, xb0, ch, cw, False)
    uv = _grid_pixels(grid, va.labels.shape) - np.array([xa0, ya0], dtype=np.float32)
    grid_crop = np.stack(
        [(2.0 * uv[..., 0] + 1.0) / cw - 1.0, (2.0 * uv[..., 1] + 1.0) / ch - 1.0], -1
    )
    visible = visible & (np.abs(grid_crop) <= 1.0).all(axis=-1)
    grid_crop = np.where(visible[..., None], grid_crop, 2.0).astype(np.float32)

    depth = _window(va.depth_mm, ya0, xa0, ch, cw, np.nan)
    known = np.isfinite(depth)
    image_a = _to_tensor(_image_window(va.image, ya0, xa0, ch, cw), jitter, rng)
    image_b = _to_tensor(_image_window(vb.image, yb0, xb0, ch, cw), jitter, rng)
    if geometry.priors:
        crops = []
        for cam, view, (y0, x0) in ((cam_a, va, (ya0, xa0)), (cam_b, vb, (yb0, xb0))):
            prior = geometry.priors[cam]
            if prior.shape != view.labels.shape:
                raise ValueError(
                    f"prior map of {cam!r} is {prior.shape}, the view is {view.labels.shape}: "
                    "build them at the same processing scale"
                )
            window = _image_window(np.asarray(prior, np.float32), y0, x0, ch, cw)
            crops.append(torch.from_numpy(np.ascontiguousarray(window))[None])
        image_a = torch.cat([image_a, crops[0]], dim=0)
        image_b = torch.cat([image_b, crops[1]], dim=0)
    return {
        "image": image_a,
        "mask": torch.from_numpy(
            _window(va.labels, ya0, xa0, ch, cw, IGNORE_INDEX).astype(np.int64)
        ),
        "image_b": image_b,
        "mask_b": torch.from_numpy(
            _window(vb.labels, yb0, xb0, ch, cw, IGNORE_INDEX).astype(np.int64)
        ),
        "grid_b_to_a": torch.from_numpy(grid_crop),
        "visible_b": torch.from_numpy(visible),
        "depth": torch.from_numpy(np.where(known, depth, 0.0).astype(np.float32)[None]),
        "depth_mask": torch.from_numpy(known[None]),
    }


def epoch_batches(
    samples: Sequence[TrainingSample],
    geometries: Mapping[str, PairGeometry],
    rng: np.random.Generator,
    *,
    batch_size: int = 8,
    crops_per_sample: int = 4,
    crop: tuple[int, int] = (128, 256),
    defect_bias: float = 0.6,
    jitter: float = 0.08,
    cross_view: bool = True,
) -> list[SegmentationBatch]:
    """One epoch of batches: ``crops_per_sample`` crop pairs of every sample, shuffled.

    Parameters
    ----------
    samples : sequence of TrainingSample
    geometries : mapping of key -> PairGeometry
    rng : numpy.random.Generator
    batch_size : int
        Crop pairs per batch (the last batch may be smaller).
    crops_per_sample, crop, defect_bias, jitter :
        See :func:`crop_pair`.
    cross_view : bool
        False leaves out the correspondence (``grid_b_to_a``, ``visible_b``): both views
        are still trained, each by its own cross-entropy only (the paper's per-view
        baseline).

    Returns
    -------
    list of SegmentationBatch
        Tensors stacked over the batch; float32 images in [0, 1], int64 labels.
    """
    if batch_size < 1 or crops_per_sample < 1:
        raise ValueError(
            f"batch_size and crops_per_sample must be >= 1, got {batch_size}, {crops_per_sample}"
        )
    if not samples:
        raise ValueError("no training samples")
    order = rng.permutation(np.repeat(np.arange(len(samples)), crops_per_sample))
    items = []
    for i in order:
        s = samples[int(i)]
        if s.geometry not in geometries:
            raise KeyError(f"sample {s.capture_id}: no geometry {s.geometry!r}")
        items.append(
            crop_pair(
                s, geometries[s.geometry], rng, crop=crop, defect_bias=defect_bias, jitter=jitter
            )
        )
    batches = []
    for start in range(0, len(items), batch_size):
        chunk = items[start : start + batch_size]
        stacked = {k: torch.stack([it[k] for it in chunk]) for k in chunk[0]}
        if not cross_view:
            stacked.pop("grid_b_to_a")
            stacked.pop("visible_b")
        batches.append(SegmentationBatch(**stacked))
    return batches
