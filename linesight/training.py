"""``linesight train``: a weld segmentation network from any archive with labels.

The I/O half of training (the pure parts are :mod:`inspection.weld.training` and
:mod:`inspection.weld.nn`):

1. :func:`load_training_set` -- every labelled ``dual_view_weld`` capture of the archive
   (or of the given days / stations): raw views, label masks and, where the labels carry
   it (the simulator's ``depth`` extra), rendered depth; each view rectified into its weld
   window and reduced to the network's processing scale. Captures without rendered depth
   (customer archives) get the nominal CAD's ray-cast depth as the depth target, on
   pixels where it is reliable (:func:`inspection.weld.training.cad_depth_target`). A
   deterministic share of the captures (by capture id) is held out for the model card's
   validation metrics.
2. Synthetic defects (:mod:`inspection.weld.training.synthetic`): as many clean training
   captures are copied with CAD-anchored defects painted into both views as the
   defective-share target asks (:func:`inspection.weld.training.synthetic_capture_count`;
   the paper's 70/30). Their appearance comes from patch GANs trained here on the
   labelled defect crops, one per class (:func:`train_appearance_gans`), or from the
   procedural fallback when a class has too few crops or ``gan_steps = 0``.
3. :func:`train_network` -- paired crops of both views (:func:`inspection.weld.training.
   epoch_batches`), ``L = L_seg (Eq. 3) + lambda_cv L_cv (Eq. 4) + lambda_depth L_depth``,
   AdamW with a cosine learning rate, a progress bar, deterministic for a seed.
4. :func:`write_model_dir` -- ``model.pt`` (a ``torch.load(weights_only=True)`` checkpoint
   with its model card), ``model_card.json``, ``gan_<class>.pt`` when trained, and
   ``training_log.json`` (timings and the loss history; kept out of the checkpoint so the
   same seed gives the same checkpoint bytes).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from inspection.io.archive import Archive, Capture, CaptureInputError
from inspection.io.images import ImageError, read_png
from inspection.io.models import WeldLabels
from inspection.metrics import segmentation_metrics, view_segmentation_stats
from inspection.weld.camera import Camera
from inspection.weld.lifting.raycast import CadSurface
from inspection.weld.nn import (
    GanBatch,
    PatchDiscriminator,
    PatchGenerator,
    channel_stats,
    create_model,
    deterministic,
    remove_bead,
    save_checkpoint,
    train_patch_gan,
    train_segmenter,
)
from inspection.weld.training import (
    CLASS_IDS,
    DEFAULT_DEFECTIVE_SHARE,
    DEFAULT_ROI_MARGIN_MM,
    PairGeometry,
    RectifiedRoi,
    SyntheticSettings,
    TrainingSample,
    WindowHits,
    cad_depth_target,
    cast_window,
    choose_hosts,
    defect_direction_px,
    defect_footprint,
    epoch_batches,
    paint_synthetic_defects,
    rectified_roi,
    rectify_view,
    sample_synthetic_defects,
    scale_view,
    scaled_shape,
    seam_proximity,
    seam_start_triangles,
    synthetic_capture_count,
    view_correspondence,
    window_start_triangles,
)
from linesight import __version__
from linesight.weld_model import ComponentFilter

__all__ = [
    "TrainingConfig",
    "TrainingError",
    "TrainingResult",
    "TrainingSet",
    "load_training_set",
    "retune_decision",
    "train_appearance_gans",
    "train_from_archive",
    "train_network",
    "decision_score",
    "decision_views",
    "labelled_captures",
    "tune_decision",
    "write_model_dir",
]

Progress = Callable[[str], None]


class TrainingError(ValueError):
    """The archive cannot be trained from (no labelled weld capture, bad labels)."""


@dataclass(frozen=True)
class TrainingConfig:
    """Everything that decides a trained model (recorded in its model card).

    Attributes
    ----------
    architecture : str
        Registry name (:func:`inspection.weld.nn.available_architectures`).
    scale : float
        Processing scale of the weld windows at the training archive's image width
        (``input_scale`` of the network; other widths are scaled to the same mm per pixel).
    depth_head : bool
        Train the monocular depth head.
    epochs, batch_size, crops_per_capture : int
        One epoch is ``crops_per_capture`` paired crops of every training capture.
    crop : (int, int)
        Crop rows, cols at the processing scale.
    defect_bias : float
        Probability of centring a crop on a defect pixel.
    jitter : float
        Photometric jitter (gain, offset).
    lr, weight_decay : float
        AdamW; the learning rate follows a cosine from ``lr`` to ``lr / 20`` over the epochs.
    lambda_cv : float
        Weight of the cross-view term (Eq. 4); ``cross_view = False`` leaves it out.
    cross_view : bool
    lambda_depth : float
    lambda_dice : float
        Weight of the soft Dice term of the defect classes
        (:func:`inspection.weld.nn.losses.soft_dice_loss`; 0 = the paper's objective).
    class_weights : (float, float, float) or None
        Cross-entropy class weights; None: ``sqrt(f_background / f_class)`` clipped to
        [1, 10] from the training labels.
    synthetic : bool
        Add synthetic defective captures.
    defective_share : float
        Target share of defective captures after augmentation (paper: 0.30).
    synthetic_captures : int or None
        Add exactly this many synthetic captures instead of the share's count.
    synthetic_settings : SyntheticSettings
    gan_steps, gan_width, gan_patch, gan_batch : int
        Patch GAN schedule and size per class; ``gan_steps = 0``: procedural appearance.
    roi_margin_mm : float
    val_fraction : float
        Share of captures held out (by capture id) for the model card's metrics and the
        decision (:func:`tune_decision`).
    seed : int
    single_thread : bool
        One torch thread: bit-identical checkpoints for a seed.
    seam_prior : bool
        Give the network the CAD seam prior as a fourth input channel
        (:func:`inspection.weld.training.geometry.seam_proximity`, docs/network.md).
    """

    architecture: str = "resnet-tiny"
    scale: float = 0.5
    depth_head: bool = True
    epochs: int = 12
    batch_size: int = 8
    crops_per_capture: int = 4
    crop: tuple[int, int] = (128, 256)
    defect_bias: float = 0.6
    jitter: float = 0.08
    lr: float = 3e-3
    weight_decay: float = 1e-4
    lambda_cv: float = 0.1
    cross_view: bool = True
    lambda_depth: float = 0.5
    lambda_dice: float = 0.0
    class_weights: tuple[float, float, float] | None = None
    synthetic: bool = True
    defective_share: float = DEFAULT_DEFECTIVE_SHARE
    synthetic_captures: int | None = None
    synthetic_settings: SyntheticSettings = field(default_factory=SyntheticSettings)
    gan_steps: int = 300
    gan_width: int = 16
    gan_patch: int = 64
    gan_batch: int = 16
    roi_margin_mm: float = DEFAULT_ROI_MARGIN_MM
    val_fraction: float = 0.1
    seed: int = 0
    single_thread: bool = False
    seam_prior: bool = False

    def __post_init__(self) -> None:
        if not 0.0 < self.scale <= 1.0:
            raise ValueError(f"scale must be in (0, 1], got {self.scale}")
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if not 0.0 <= self.defective_share < 1.0:
            raise ValueError(f"defective_share must be in [0, 1), got {self.defective_share}")
        if min(self.crop) < 16:
            raise ValueError(f"crop must be at least 16 x 16, got {self.crop}")

    def to_card(self) -> dict[str, Any]:
        """Plain values for the model card."""
        d = asdict(self)
        d["crop"] = list(self.crop)
        d["class_weights"] = None if self.class_weights is None else list(self.class_weights)
        d["synthetic_settings"] = {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in d["synthetic_settings"].items()
        }
        return d


# --------------------------------------------------------------------------- data
@dataclass(frozen=True, eq=False)
class StationGeometry:
    """What one (station, calibration, CAD) decides: windows, CAD hits, correspondences."""

    key: str
    surface: CadSurface
    rois: dict[str, RectifiedRoi]
    hits: dict[str, WindowHits]  # at the processing scale
    pair: PairGeometry
    image_width: int
    full_hits: dict[str, WindowHits] = field(default_factory=dict)  # full window, lazily

    def full_resolution_hits(self) -> dict[str, WindowHits]:
        if not self.full_hits:
            for name, roi in self.rois.items():
                same = self.hits[name].shape == roi.shape
                self.full_hits[name] = self.hits[name] if same else cast_window(roi, self.surface)
        return self.full_hits


@dataclass
class TrainingSet:
    """The loaded training data."""

    archive: Path
    train: list[TrainingSample]
    val: list[Capture]
    geometries: dict[str, StationGeometry]
    clean_train: list[Capture]
    real_patches: dict[str, list[tuple[np.ndarray, np.ndarray]]]
    depth_source: dict[str, int]
    days: list[str]
    stations: list[str]
    skipped: list[str]
    capture_ids: list[str]


def _silent(_: str) -> None:
    return None


def _held_out(capture_id: str, fraction: float) -> bool:
    """Deterministic split by capture id (independent of the archive's order and size)."""
    h = int(hashlib.sha256(capture_id.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
    return h < fraction


def _labels_folder(archive: Archive, capture: Capture) -> Path:
    ref = capture.ref
    return archive.root / "labels" / ref.day / ref.station_id / ref.capture_id


def read_rendered_depth(archive: Archive, capture: Capture, camera: str) -> np.ndarray | None:
    """The simulator's rendered depth of one view (a labels extra, not archive-v1), if any.

    ``labels.json`` may carry ``"depth": {"files": {camera: png}, "unit_mm": u, "no_hit": z}``;
    the PNG is one-channel 16-bit, camera-frame z in units of ``u`` mm, ``z`` where the ray
    misses.

    Returns
    -------
    ndarray of shape (H, W), float32, mm, NaN where unknown; or None without depth.

    Raises
    ------
    CaptureInputError
        The depth entry is malformed or its PNG unreadable (names the file).
    """
    folder = _labels_folder(archive, capture)
    name = f"labels/{capture.ref.day}/{capture.ref.station_id}/{capture.capture_id}"
    try:
        data = json.loads((folder / "labels.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    depth = data.get("depth") if isinstance(data, dict) else None
    if not isinstance(depth, dict):
        return None
    files = depth.get("files") or {}
    if camera not in files:
        return None
    rel = files[camera]
    try:
        unit = float(depth.get("unit_mm", 0.01))
        no_hit = float(depth.get("no_hit", 0))
    except (TypeError, ValueError):
        raise CaptureInputError(
            f"{name}/labels.json: depth.unit_mm / no_hit must be numbers"
        ) from None
    path = (folder / str(rel)).resolve()
    if folder.resolve() not in path.parents:
        raise CaptureInputError(
            f"{name}/labels.json: depth file {rel!r} lies outside the labels folder"
        )
    size = tuple(capture.calibration.cameras[camera].image_size)
    try:
        raw = read_png(path, channels=1, size=size, bit_depths=(8, 16), name=f"{name}/{rel}")
    except ImageError as exc:
        raise CaptureInputError(str(exc)) from None
    out = raw.astype(np.float32) * np.float32(unit)
    out[raw == no_hit] = np.nan
    return out


def _geometry_key(capture: Capture) -> str:
    return f"{capture.station_id}/{capture.meta.calibration_id}/{capture.meta.part.cad_id}"


def _build_geometry(capture: Capture, config: TrainingConfig) -> StationGeometry:
    cal = capture.calibration
    cams = {n: Camera.from_calibration(n, cal.cameras[n]) for n in capture.cameras}
    surface = CadSurface.from_cad_model(capture.cad)
    seams = [s.polyline_mm for s in surface.seams]
    widths = [s.width_mm for s in surface.seams]
    rois = {
        n: rectified_roi(c, seams, widths_mm=widths, margin_mm=config.roi_margin_mm)
        for n, c in cams.items()
    }
    hits = {
        n: cast_window(r, surface, shape=scaled_shape(r.shape, config.scale))
        for n, r in rois.items()
    }
    names = tuple(capture.cameras)
    if len(names) != 2:
        raise TrainingError(
            f"capture {capture.capture_id}: training needs exactly two views, it has {len(names)}"
        )
    a, b = names
    corr = {
        (a, b): view_correspondence(hits[a], rois[b], surface),
        (b, a): view_correspondence(hits[b], rois[a], surface),
    }
    priors = {n: seam_proximity(h, seams) for n, h in hits.items()} if config.seam_prior else {}
    width = next(iter(cams.values())).width
    return StationGeometry(
        _geometry_key(capture), surface, rois, hits, PairGeometry((a, b), corr, priors), width
    )


def _read_views(
    archive: Archive, capture: Capture, geom: StationGeometry, depth_count: dict[str, int]
):
    """Rectified full-resolution windows of one labelled capture: {camera: WindowArrays}."""
    out = {}
    for cam in capture.cameras:
        mask = archive.label_mask(capture, cam)
        if mask is None:
            return None
        image = capture.view_image(cam)
        depth = read_rendered_depth(archive, capture, cam)
        window = rectify_view(geom.rois[cam], image, mask, depth)
        if depth is None:
            cad_depth, _ = cad_depth_target(geom.full_resolution_hits()[cam])
            window = type(window)(window.image, window.labels, cad_depth)
            depth_count["cad"] = depth_count.get("cad", 0) + 1
        else:
            depth_count["rendered"] = depth_count.get("rendered", 0) + 1
        out[cam] = window
    return out


def _defect_patches(window, size: int, rng: np.random.Generator, per_component: int = 2):
    """(class -> [(rgb patch, mask patch)]) around the defect components of one window."""
    out: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    h, w = window.labels.shape
    if h < size or w < size:
        return out
    for name, cid in CLASS_IDS.items():
        n, comp = cv2.connectedComponents((window.labels == cid).astype(np.uint8), connectivity=8)
        for k in range(1, n):
            rows, cols = np.nonzero(comp == k)
            for _ in range(per_component):
                j = int(rng.integers(len(rows)))
                y0 = int(np.clip(rows[j] - size // 2, 0, h - size))
                x0 = int(np.clip(cols[j] - size // 2, 0, w - size))
                lab = window.labels[y0 : y0 + size, x0 : x0 + size]
                if np.any(lab == 255):
                    continue
                out.setdefault(name, []).append(
                    (window.image[y0 : y0 + size, x0 : x0 + size].copy(), lab == cid)
                )
    return out


def load_training_set(
    archive_path: Path,
    config: TrainingConfig,
    *,
    days: Sequence[str] | None = None,
    stations: Sequence[str] | None = None,
    max_captures: int | None = None,
    progress: Progress = _silent,
) -> TrainingSet:
    """Read every labelled weld capture and build the training views (module docstring, 1).

    Raises
    ------
    TrainingError
        No labelled dual-view weld capture in the selection.
    inspection.io.archive.ArchiveError
        The archive cannot be read.
    """
    archive = Archive(Path(archive_path))
    rng = np.random.default_rng([config.seed, 1])
    geometries: dict[str, StationGeometry] = {}
    train: list[TrainingSample] = []
    val: list[Capture] = []
    clean: list[Capture] = []
    patches: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    depth_count: dict[str, int] = {}
    skipped: list[str] = []
    used_days: set[str] = set()
    used_stations: set[str] = set()
    ids: list[str] = []
    for item in archive.scan(days, stations):
        if not isinstance(item, Capture):
            skipped.append(f"{item.path}: {item.error}")
            continue
        if item.kind != "dual_view_weld":
            continue
        try:
            labels = archive.labels(item)
        except CaptureInputError as exc:
            skipped.append(f"{item.ref.path}: {exc}")
            continue
        if not isinstance(labels, WeldLabels) or not all(c in labels.masks for c in item.cameras):
            continue
        if max_captures is not None and len(ids) >= max_captures:
            break
        key = _geometry_key(item)
        try:
            if key not in geometries:
                progress(f"geometry of {key}: weld windows, CAD hits, cross-view correspondence")
                geometries[key] = _build_geometry(item, config)
            ids.append(item.capture_id)
            used_days.add(item.ref.day)
            used_stations.add(item.station_id)
            if _held_out(item.capture_id, config.val_fraction):
                val.append(item)
                continue
            windows = _read_views(archive, item, geometries[key], depth_count)
        except (CaptureInputError, ValueError) as exc:
            skipped.append(f"{item.ref.path}: {exc}")
            continue
        if windows is None:
            continue
        views = {cam: scale_view(w, config.scale) for cam, w in windows.items()}
        sample = TrainingSample(item.capture_id, key, views)
        train.append(sample)
        if sample.defective:
            for w in windows.values():
                for name, found in _defect_patches(w, config.gan_patch, rng).items():
                    patches.setdefault(name, []).extend(found)
        else:
            clean.append(item)
        progress(f"read {item.capture_id} ({len(train)} training, {len(val)} held out)")
    if not train:
        raise TrainingError(
            f"{archive_path}: no labelled dual_view_weld capture to train on"
            + (f" in days {list(days)}" if days else "")
            + (f" at stations {list(stations)}" if stations else "")
            + "; labels/ must hold labels.json with a mask for every camera"
        )
    return TrainingSet(
        archive=archive.root,
        train=train,
        val=val,
        geometries=geometries,
        clean_train=clean,
        real_patches=patches,
        depth_source=depth_count,
        days=sorted(used_days),
        stations=sorted(used_stations),
        skipped=skipped,
        capture_ids=sorted(ids),
    )


# --------------------------------------------------------------------------- synthetic
@dataclass
class _Host:
    capture: Capture
    windows: dict[str, Any]
    defects: list[Any]
    masks: dict[str, list[tuple[str, np.ndarray]]]
    along: dict[str, list[tuple[float, float] | None]]  # each defect's direction, per view


def _prepare_hosts(ts: TrainingSet, config: TrainingConfig, progress: Progress) -> list[_Host]:
    n_real = len(ts.train)
    n_def = sum(s.defective for s in ts.train)
    count = (
        config.synthetic_captures
        if config.synthetic_captures is not None
        else synthetic_capture_count(n_real, n_def, config.defective_share)
    )
    if not config.synthetic or count == 0 or not ts.clean_train:
        return []
    archive = Archive(ts.archive)
    rng = np.random.default_rng([config.seed, 2])
    hosts = choose_hosts(list(range(len(ts.clean_train))), count, rng)
    starts: dict[str, np.ndarray] = {}
    far_starts: dict[str, np.ndarray] = {}
    out = []
    for k, h in enumerate(hosts):
        cap = ts.clean_train[int(h)]
        geom = ts.geometries[_geometry_key(cap)]
        if geom.key not in starts:
            starts[geom.key] = seam_start_triangles(
                geom.surface, config.synthetic_settings.start_near_seam_mm
            )
            far_starts[geom.key] = window_start_triangles(
                geom.surface,
                list(geom.hits.values()),
                min_cos_incidence=config.synthetic_settings.window_min_cos_incidence,
            )
        windows = _read_views(archive, cap, geom, {})
        if windows is None:
            continue
        defects = sample_synthetic_defects(
            geom.surface, rng, config.synthetic_settings, starts[geom.key], far_starts[geom.key]
        )
        full = geom.full_resolution_hits()
        masks = {
            cam: [(d.class_name, defect_footprint(full[cam], d)) for d in defects]
            for cam in windows
        }
        along = {cam: [defect_direction_px(full[cam], d) for d in defects] for cam in windows}
        out.append(_Host(cap, windows, defects, masks, along))
        progress(f"synthetic defects {k + 1}/{len(hosts)} on {cap.capture_id}")
    return out


def _gan_batches(
    clean: list[tuple[np.ndarray, np.ndarray]],
    real: list[tuple[np.ndarray, np.ndarray]],
    config: TrainingConfig,
    rng: np.random.Generator,
) -> list[GanBatch]:
    def stack(items, idx):
        rgb = np.stack([items[i][0] for i in idx]).astype(np.float32) / 255.0
        m = np.stack([items[i][1] for i in idx]).astype(np.float32)
        return torch.from_numpy(rgb.transpose(0, 3, 1, 2).copy()), torch.from_numpy(
            m[:, None].copy()
        )

    out = []
    for _ in range(config.gan_steps):
        ci = rng.integers(len(clean), size=config.gan_batch)
        ri = rng.integers(len(real), size=config.gan_batch)
        c, cm = stack(clean, ci)
        r, rm = stack(real, ri)
        out.append(GanBatch(c, cm, r, rm))
    return out


def train_appearance_gans(
    hosts: Sequence[_Host],
    real_patches: dict[str, list[tuple[np.ndarray, np.ndarray]]],
    config: TrainingConfig,
    *,
    min_patches: int = 8,
    progress: bool = True,
) -> dict[str, PatchGenerator]:
    """One patch GAN per defect class on (clean crop + synthetic mask, real defect crop) pairs.

    Clean crops are taken around the synthetic masks rasterised on the clean host windows
    (so the generator learns to paint where synthetic defects will be painted); real crops
    around the labelled defects. With ``synthetic_settings.remove_bead`` the clean
    missing-weld crops have the bead taken out under the mask (``remove_bead``), as the
    painting does: the generator (the identity at start) then paints on the bare surface
    that the real missing-weld crops show. A class with fewer than ``min_patches`` crops
    of either kind gets no generator (procedural fallback).
    """
    size = config.gan_patch
    bare = config.synthetic_settings.remove_bead
    rng = np.random.default_rng([config.seed, 3])
    clean: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for host in hosts:
        for cam, items in host.masks.items():
            img = host.windows[cam].image
            h, w = img.shape[:2]
            if h < size or w < size:
                continue
            for (cls, mask), along in zip(items, host.along[cam], strict=True):
                rows, cols = np.nonzero(mask)
                if len(rows) == 0:
                    continue
                j = int(rng.integers(len(rows)))
                y0 = int(np.clip(rows[j] - size // 2, 0, h - size))
                x0 = int(np.clip(cols[j] - size // 2, 0, w - size))
                patch = img[y0 : y0 + size, x0 : x0 + size].copy()
                patch_mask = mask[y0 : y0 + size, x0 : x0 + size].copy()
                if cls == "missing_weld" and bare:
                    patch = remove_bead(patch, patch_mask, along=along)
                clean.setdefault(cls, []).append((patch, patch_mask))
    generators = {}
    for k, cls in enumerate(sorted(CLASS_IDS)):
        c, r = clean.get(cls, []), real_patches.get(cls, [])
        if config.gan_steps <= 0 or len(c) < min_patches or len(r) < min_patches:
            continue
        with deterministic(config.seed + 100 + k, single_thread=config.single_thread):
            gen = PatchGenerator(config.gan_width)
            disc = PatchDiscriminator(config.gan_width)
        batches = _gan_batches(c, r, config, rng)
        train_patch_gan(
            batches,
            gen,
            disc,
            seed=config.seed + 200 + k,
            single_thread=config.single_thread,
            progress=progress,
        )
        generators[cls] = gen
    return generators


def _synthetic_samples(
    hosts: Sequence[_Host],
    ts: TrainingSet,
    config: TrainingConfig,
    generators: dict[str, PatchGenerator],
) -> list[TrainingSample]:
    rng = np.random.default_rng([config.seed, 4])
    out = []
    for k, host in enumerate(hosts):
        geom = ts.geometries[_geometry_key(host.capture)]
        full = geom.full_resolution_hits()
        images = {cam: w.image for cam, w in host.windows.items()}
        labels = {cam: w.labels for cam, w in host.windows.items()}
        images, labels, summary = paint_synthetic_defects(
            images,
            labels,
            full,
            host.defects,
            rng,
            config.synthetic_settings,
            generators=generators,
        )
        if not any(summary["painted"].values()):
            continue
        views = {
            cam: scale_view(type(w)(images[cam], labels[cam], w.depth_mm), config.scale)
            for cam, w in host.windows.items()
        }
        out.append(
            TrainingSample(f"{host.capture.capture_id}+syn{k}", geom.key, views, synthetic=True)
        )
    return out


# --------------------------------------------------------------------------- training
def _class_weights(samples: Iterable[TrainingSample]) -> tuple[float, float, float]:
    counts = np.zeros(3)
    for s in samples:
        for v in s.views.values():
            counts += np.bincount(v.labels[v.labels < 3].ravel(), minlength=3)[:3]
    f = counts / max(counts.sum(), 1.0)
    w = [1.0] + [
        float(np.clip(np.sqrt(f[0] / f[c]), 1.0, 10.0)) if f[c] > 0 else 1.0 for c in (1, 2)
    ]
    return (w[0], round(w[1], 4), round(w[2], 4))


def train_network(
    samples: Sequence[TrainingSample],
    geometries: dict[str, StationGeometry],
    config: TrainingConfig,
    *,
    progress: bool = True,
) -> tuple[torch.nn.Module, list[dict[str, float]], dict[str, Any]]:
    """Build and train the network on paired crops (module docstring, 3).

    Returns
    -------
    model : WeldNet
        In eval mode.
    history : list of dict
        One entry per step (``epoch``, ``step``, ``loss``, ``ce``, ``cv``, ``depth``, ``lr``).
    info : dict
        ``mean``, ``std``, ``class_weights``, ``steps``.
    """
    from tqdm.auto import tqdm

    images, masks = [], []
    for s in samples:
        if s.synthetic:
            continue
        for v in s.views.values():
            images.append(v.image)
            masks.append(v.labels != 255)
    mean, std = channel_stats(images, masks)
    weights = config.class_weights or _class_weights(samples)
    with deterministic(config.seed, single_thread=config.single_thread):
        model = create_model(
            config.architecture,
            depth_head=config.depth_head,
            mean=mean,
            std=std,
            input_scale=config.scale,
            prior_channels=1 if config.seam_prior else 0,
        )
        opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    pair_geoms = {k: g.pair for k, g in geometries.items()}
    history: list[dict[str, float]] = []
    bar = tqdm(range(config.epochs), desc="training", unit="epoch", disable=not progress)
    for epoch in bar:
        lr = config.lr * (0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * epoch / config.epochs)))
        for group in opt.param_groups:
            group["lr"] = lr
        rng = np.random.default_rng([config.seed, 5, epoch])
        batches = epoch_batches(
            samples,
            pair_geoms,
            rng,
            batch_size=config.batch_size,
            crops_per_sample=config.crops_per_capture,
            crop=config.crop,
            defect_bias=config.defect_bias,
            jitter=config.jitter,
            cross_view=config.cross_view,
        )
        steps = train_segmenter(
            batches,
            model,
            optimizer=opt,
            lambda_cv=config.lambda_cv if config.cross_view else 0.0,
            lambda_depth=config.lambda_depth,
            lambda_dice=config.lambda_dice,
            class_weights=torch.tensor(weights, dtype=torch.float32),
            seed=config.seed * 1000 + epoch,
            single_thread=config.single_thread,
            progress=progress,
        )
        offset = len(history)
        for rec in steps:
            history.append({**rec, "epoch": epoch, "step": offset + int(rec["step"]), "lr": lr})
        bar.set_postfix(loss=f"{np.mean([r['loss'] for r in steps]):.4f}")
    model.eval()
    return (
        model,
        history,
        {
            "mean": list(mean),
            "std": list(std),
            "class_weights": list(weights),
            "steps": len(history),
        },
    )


#: Candidate per-class probability multipliers (scratch, missing weld) for the decision.
MULTIPLIER_GRID = (0.125, 0.18, 0.25, 0.35, 0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0)
#: Candidate smallest defect components (raw pixels at the reference width), per class.
MIN_AREA_GRID = (0.0, 10.0, 20.0, 40.0, 80.0, 160.0, 320.0)
#: Candidate lowest component peak probabilities, per class.
MIN_PEAK_GRID = (0.0, 0.4, 0.5, 0.6, 0.7, 0.8)
#: What :func:`tune_decision` maximises, as written into the model card.
DECISION_OBJECTIVE = (
    "(mIoU + overall defect-level recall + view-level specificity) / 3, metrics-v1, "
    "on the held-out and tuning views"
)

DecisionView = tuple[str, str, np.ndarray, np.ndarray]


def decision_score(result: Any) -> float:
    """The decision objective of a metrics-v1 2D result (:data:`DECISION_OBJECTIVE`).

    ``mIoU`` and the overall defect-level recall reward finding and covering defects; the
    view-level specificity (clean views without a predicted defect component, metrics-v1
    image confusion ``TN / (TN + FP)``) is the precision term: without it the tuning
    trades every clean module for a little recall (the 4-epoch ablation models were tuned
    to 48 of 50 clean views flagged). A term that is undefined (no defect, no clean view)
    is left out of the mean.
    """
    tn, fp = int(result.image.tn), int(result.image.fp)
    parts = [result.miou, result.defect_recall.get("overall", math.nan)]
    parts.append(tn / (tn + fp) if tn + fp else math.nan)
    parts = [float(v) for v in parts if not math.isnan(v)]
    return float(np.mean(parts)) if parts else 0.0


def tune_decision(
    views: Sequence[DecisionView],
    *,
    multipliers: Sequence[float] = MULTIPLIER_GRID,
    min_areas: Sequence[float] = MIN_AREA_GRID,
    min_peaks: Sequence[float] = MIN_PEAK_GRID,
    sweeps: int = 2,
) -> tuple[tuple[float, float, float], ComponentFilter, dict[str, Any]]:
    """The decision (per-class multipliers and component filter,
    :func:`linesight.weld_model.raw_class_decision`) that maximises :func:`decision_score`
    on labelled views.

    Class-weighted cross-entropy biases the probabilities towards the weighted classes
    (the multipliers undo that); thin false components on bead shadows and glare have a
    low peak probability or few pixels (the filter drops them). The six parameters (a
    multiplier, a smallest area and a lowest peak per defect class) are searched
    coordinate-wise over the grids, ``sweeps`` times, candidates nearest the neutral value
    first, so ties keep the plain argmax without a filter.

    Parameters
    ----------
    views : sequence of (capture_id, camera, truth (H, W) uint8, proba (3, H, W) float32)
        Raw-pixel truth masks and class probabilities at the model's reference width.
    multipliers, min_areas, min_peaks : sequence of float
        Candidate values of each parameter.
    sweeps : int

    Returns
    -------
    multipliers : (1.0, m_scratch, m_missing_weld)
    components : ComponentFilter
    metrics : dict
        The metrics-v1 2D scores of the chosen decision, plus ``objective``.
    """
    from linesight.weld_model import class_decision, drop_weak_components

    decided = {}

    def masks(m: tuple[float, float, float]) -> list[tuple[np.ndarray, np.ndarray]]:
        if m not in decided:
            decided.clear()
            decided[m] = [class_decision(p, m) for _, _, _, p in views]
        return decided[m]

    def score(params: list[float]) -> tuple[float, Any]:
        m = (1.0, params[0], params[1])
        rule = ComponentFilter((0.0, params[2], params[3]), (0.0, params[4], params[5]))
        stats = []
        for (c, cam, t, p), (mask, conf) in zip(views, masks(m), strict=True):
            if rule.active:
                mask, _ = drop_weak_components(mask, conf, p, rule)
            stats.append(view_segmentation_stats(t, mask, capture_id=c, camera=cam))
        res = segmentation_metrics(stats)
        return decision_score(res), res

    grids = [multipliers, multipliers, min_areas, min_areas, min_peaks, min_peaks]
    neutral = [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    best = list(neutral)
    best_value, best_res = score(best)
    for _ in range(sweeps):
        # multipliers first (they change the masks), then the filter of each class
        for k in (0, 1, 2, 3, 4, 5):
            if k == 0 or k == 1:
                order = sorted(grids[k], key=lambda v: abs(math.log(v)))
            else:
                order = sorted(grids[k])
            for g in order:
                trial = list(best)
                trial[k] = float(g)
                value, res = score(trial)
                if value > best_value + 1e-9:
                    best, best_value, best_res = trial, value, res
    metrics = best_res.to_json()
    metrics["objective"] = best_value
    rule = ComponentFilter((0.0, best[2], best[3]), (0.0, best[4], best[5]))
    return (1.0, best[0], best[1]), rule, metrics


def decision_views(model, archive: Archive, captures: Sequence[Capture]) -> list[DecisionView]:
    """Raw-pixel truth and class probabilities of labelled captures through the inference
    path (:func:`linesight.weld_model.segment_views` of a :class:`~linesight.weld_model.
    WeldModel`)."""
    from linesight.weld_model import capture_rois, segment_views

    views = []
    surfaces: dict[str, CadSurface] = {}  # the seam prior's CAD, one per station and CAD
    for cap in captures:
        images = {cam: cap.view_image(cam) for cam in cap.cameras}
        surface = None
        if model.network.prior_channels:
            key = _geometry_key(cap)
            if key not in surfaces:
                surfaces[key] = CadSurface.from_cad_model(cap.cad)
            surface = surfaces[key]
        seg = segment_views(model, images, capture_rois(model, cap), surface=surface)
        for cam in cap.cameras:
            truth = archive.label_mask(cap, cam)
            if truth is None:
                continue
            raw = seg[cam].roi.to_raw(seg[cam].window_proba, fill=(1.0, 0.0, 0.0))
            views.append((cap.capture_id, cam, truth, raw))
    return views


def labelled_captures(archive: Archive) -> list[Capture]:
    """Every dual-view weld capture of an archive with a label mask for each camera."""
    out = []
    for item in archive.scan():
        if not isinstance(item, Capture) or item.kind != "dual_view_weld":
            continue
        try:
            labels = archive.labels(item)
        except CaptureInputError:
            continue
        if isinstance(labels, WeldLabels) and all(c in labels.masks for c in item.cameras):
            out.append(item)
    return out


def _decision_block(
    multipliers: Sequence[float], rule: ComponentFilter, tuned_on: str
) -> dict[str, Any]:
    return {
        "class_multipliers": list(multipliers),
        **rule.to_card(),
        "tuned_on": tuned_on,
        "objective": DECISION_OBJECTIVE,
    }


def _validate(
    model, ts: TrainingSet, config: TrainingConfig, tune_archive: Path | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """metrics-v1 2D scores of the held-out captures through the inference path, and the
    decision tuned on them and on every labelled capture of ``tune_archive``."""
    from linesight.weld_model import WeldModel, class_decision

    tune: list[Capture] = []
    tune_root = None
    if tune_archive is not None:
        tune_root = Archive(Path(tune_archive))
        tune = labelled_captures(tune_root)
        if not tune:
            raise TrainingError(f"{tune_archive}: no labelled dual_view_weld capture to tune on")
    if not ts.val and not tune:
        return {}, {}
    widths = sorted({g.image_width for g in ts.geometries.values()})
    card = {"processing": {"reference_width": widths[0], "roi_margin_mm": config.roi_margin_mm}}
    wm = WeldModel(model, Path("<training>"), card)
    held = decision_views(wm, Archive(ts.archive), ts.val) if ts.val else []
    extra = decision_views(wm, tune_root, tune) if tune_root is not None else []
    metrics: dict[str, Any] = {"validation_captures": len(ts.val)}
    if held:
        metrics["validation_argmax"] = segmentation_metrics(
            view_segmentation_stats(t, class_decision(p)[0], capture_id=c, camera=cam)
            for c, cam, t, p in held
        ).to_json()
    multipliers, rule, tuned = tune_decision(held + extra)
    if held:
        from linesight.weld_model import drop_weak_components

        stats = []
        for c, cam, t, p in held:
            mask, conf = class_decision(p, multipliers)
            if rule.active:
                mask, _ = drop_weak_components(mask, conf, p, rule)
            stats.append(view_segmentation_stats(t, mask, capture_id=c, camera=cam))
        metrics["validation"] = segmentation_metrics(stats).to_json()
    if extra:
        metrics["tuning"] = tuned
        metrics["tuning_archive"] = Path(tune_archive).name if tune_archive else None
        metrics["tuning_captures"] = len(tune)
    where = [f"{len(ts.val)} held-out captures"] if ts.val else []
    if tune:
        where.append(f"{len(tune)} captures of tuning archive {Path(tune_archive).name}")
    return metrics, _decision_block(multipliers, rule, " + ".join(where))


@dataclass
class TrainingResult:
    """A trained model and everything the model directory records."""

    model: torch.nn.Module
    card: dict[str, Any]
    generators: dict[str, PatchGenerator]
    history: list[dict[str, float]]
    timings: dict[str, float]


def _version(model: torch.nn.Module) -> str:
    h = hashlib.sha256()
    for name, t in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return f"weld-net-{h.hexdigest()[:12]}"


def _plain(value: Any) -> Any:
    """JSON/torch-safe plain values (floats, lists, dicts); NaN becomes None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, float | np.floating):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def train_from_archive(
    archive_path: Path,
    config: TrainingConfig,
    *,
    days: Sequence[str] | None = None,
    stations: Sequence[str] | None = None,
    max_captures: int | None = None,
    tune_archive: Path | None = None,
    progress: bool = True,
    log: Progress = _silent,
) -> TrainingResult:
    """Load, augment, train and validate (module docstring, 1-3).

    ``tune_archive``: another labelled archive whose captures join the held-out ones for
    tuning the decision (:func:`tune_decision`); nothing of it is trained on.
    """
    timings: dict[str, float] = {}
    t0, c0 = time.perf_counter(), time.process_time()
    ts = load_training_set(
        archive_path, config, days=days, stations=stations, max_captures=max_captures, progress=log
    )
    timings["load_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    hosts = _prepare_hosts(ts, config, log)
    generators = (
        train_appearance_gans(hosts, ts.real_patches, config, progress=progress) if hosts else {}
    )
    synthetic = _synthetic_samples(hosts, ts, config, generators)
    timings["synthetic_s"] = time.perf_counter() - t1
    log(
        f"{len(ts.train)} real training captures ({sum(s.defective for s in ts.train)} defective), "
        f"{len(synthetic)} synthetic, {len(ts.val)} held out"
    )
    t2 = time.perf_counter()
    model, history, info = train_network(
        ts.train + synthetic, ts.geometries, config, progress=progress
    )
    timings["train_s"] = time.perf_counter() - t2
    t3 = time.perf_counter()
    log("validating and tuning the decision")
    metrics, decision = _validate(model, ts, config, tune_archive)
    timings["validate_s"] = time.perf_counter() - t3
    timings["total_s"] = time.perf_counter() - t0
    timings["cpu_s"] = time.process_time() - c0
    widths = sorted({g.image_width for g in ts.geometries.values()})
    all_samples = ts.train + synthetic
    card = {
        "version": _version(model),
        "data": {
            "archive": ts.archive.name,
            "days": ts.days,
            "stations": ts.stations,
            "captures": len(ts.capture_ids),
            "capture_ids_sha256": hashlib.sha256("\n".join(ts.capture_ids).encode()).hexdigest(),
            "train_captures": len(ts.train),
            "train_defective": sum(s.defective for s in ts.train),
            "validation_captures": len(ts.val),
            "synthetic_captures": len(synthetic),
            "defective_share_after_augmentation": sum(s.defective for s in all_samples)
            / len(all_samples),
            "gan_classes": sorted(generators),
            "depth_targets": dict(sorted(ts.depth_source.items())),
            "image_widths": widths,
            "skipped": len(ts.skipped),
            "tuning_archive": None if tune_archive is None else Path(tune_archive).name,
        },
        "training": {
            **config.to_card(),
            **{k: v for k, v in info.items() if k != "steps"},
            "steps": info["steps"],
            "final_loss": float(np.mean([h["loss"] for h in history[-20:]])),
        },
        "metrics": metrics,
        "decision": decision
        or {"class_multipliers": [1.0, 1.0, 1.0], "tuned_on": "nothing (no held-out captures)"},
        "processing": {"reference_width": widths[0], "roi_margin_mm": config.roi_margin_mm},
        "linesight_version": __version__,
        "notes": "Eq. 3 cross-entropy"
        + (" + Eq. 4 cross-view KL" if config.cross_view else " only (no cross-view term)")
        + ("; synthetic CAD-anchored defects" if synthetic else "; no synthetic defects"),
    }
    if len(widths) > 1:
        card["notes"] += f"; trained on several image widths {widths}, reference = the first"
    return TrainingResult(model, _plain(card), generators, history, timings)


def write_model_dir(out: Path, result: TrainingResult, *, command: str = "") -> dict[str, Path]:
    """Write ``model.pt``, ``model_card.json``, ``gan_<class>.pt`` and ``training_log.json``.

    Returns
    -------
    dict of str -> Path
    """
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TrainingError(
            f"{out}: cannot create the model folder ({exc.strerror or exc})"
        ) from None
    paths = {
        "model": out / "model.pt",
        "card": out / "model_card.json",
        "log": out / "training_log.json",
    }
    state = save_checkpoint(result.model, model_card=result.card)
    tmp = paths["model"].with_suffix(".pt.tmp")
    torch.save(state, tmp)
    os.replace(tmp, paths["model"])
    for cls, gen in result.generators.items():
        p = out / f"gan_{cls}.pt"
        torch.save(
            {
                "format": "linesight.weld-gan/1",
                "class": cls,
                "width": int(gen.enc0[0].out_channels),
                "state_dict": {k: v.detach().cpu().clone() for k, v in gen.state_dict().items()},
            },
            p,
        )
        paths[f"gan_{cls}"] = p
    paths["card"].write_text(json.dumps(result.card, indent=2) + "\n", encoding="utf-8")
    log = {
        "command": command,
        "timings_s": result.timings,
        "torch_threads": torch.get_num_threads(),
        "cpu": platform.processor() or platform.machine(),
        "history": result.history,
    }
    paths["log"].write_text(json.dumps(_plain(log)) + "\n", encoding="utf-8")
    return paths


def retune_decision(
    checkpoint: Path,
    archive: Path | None,
    *,
    tune_archive: Path | None = None,
    log: Progress = _silent,
) -> TrainingResult:
    """Re-tune the decision of a trained checkpoint without retraining it.

    The views are those :func:`train_from_archive` tunes on: the held-out captures of
    ``archive`` (the checkpoint's ``training.val_fraction`` split by capture id) and every
    labelled capture of ``tune_archive``. The weights (and so the card's ``version``) stay
    as they are; the card's ``decision`` block and ``metrics.tuning`` are replaced.

    Raises
    ------
    TrainingError
        The checkpoint cannot be read, or there is nothing to tune on.
    """
    from inspection.weld.nn import load_model
    from linesight.weld_model import WeldModel

    t0, c0 = time.perf_counter(), time.process_time()
    try:
        state = torch.load(Path(checkpoint), map_location="cpu", weights_only=True)
        network = load_model(state)
    except Exception as exc:  # torch raises several types for a bad file
        raise TrainingError(f"{checkpoint}: not a weld network checkpoint ({exc})") from None
    card = json.loads(json.dumps(state.get("model_card") or {}))
    wm = WeldModel(network, Path(checkpoint), card)
    fraction = float((card.get("training") or {}).get("val_fraction", 0.1))
    views: list[DecisionView] = []
    where = []
    if archive is not None:
        root = Archive(Path(archive))
        held = [c for c in labelled_captures(root) if _held_out(c.capture_id, fraction)]
        log(f"{len(held)} held-out captures of {root.root.name}")
        views += decision_views(wm, root, held)
        if held:
            where.append(f"{len(held)} held-out captures")
    if tune_archive is not None:
        troot = Archive(Path(tune_archive))
        tune = labelled_captures(troot)
        log(f"{len(tune)} captures of tuning archive {troot.root.name}")
        views += decision_views(wm, troot, tune)
        if tune:
            where.append(f"{len(tune)} captures of tuning archive {troot.root.name}")
    if not views:
        raise TrainingError("nothing to tune the decision on: no held-out or tuning capture")
    multipliers, rule, tuned = tune_decision(views)
    card["decision"] = _decision_block(multipliers, rule, " + ".join(where))
    card.setdefault("metrics", {})["tuning"] = tuned
    card.setdefault("data", {})["tuning_archive"] = (
        None if tune_archive is None else Path(tune_archive).name
    )
    timings = {"total_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
    return TrainingResult(network, _plain(card), {}, [], timings)


def config_from_options(**options: Any) -> TrainingConfig:
    """A :class:`TrainingConfig` from CLI options (None = default)."""
    base = TrainingConfig()
    values = {k: v for k, v in options.items() if v is not None}
    return replace(base, **values)
