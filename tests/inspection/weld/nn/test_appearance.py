"""Alpha blending and the procedural defect appearance."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from inspection.weld.nn import (
    PatchGenerator,
    blend_defect,
    procedural_defect,
    remove_bead,
    synthesize_defect,
)


def _clean(shape=(48, 64), seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    shading = 90 + 80 * xx / shape[1] + 20 * yy / shape[0]
    image = shading[..., None] + rng.normal(0, 4, (*shape, 3))
    return np.clip(image, 0, 255).astype(np.uint8)


def _scratch_mask(shape=(48, 64)) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    cv2.line(mask, (8, 30), (56, 14), 1, 3)
    return mask.astype(bool)


@pytest.mark.parametrize("softness", [0.0, 1.0, 2.5])
def test_blend_keeps_pixels_outside_the_softened_mask(softness):
    clean, mask = _clean(), _scratch_mask()
    generated = np.full_like(clean, 255)
    out = blend_defect(clean, generated, mask, 0.8, softness, 3.0, np.random.default_rng(0))
    radius = int(np.ceil(3 * softness))
    grown = cv2.dilate(mask.astype(np.uint8), np.ones((2 * radius + 1,) * 2, np.uint8)).astype(bool)
    assert out.dtype == np.uint8
    assert np.array_equal(out[~grown], clean[~grown])
    assert np.all(out[mask].astype(int) > clean[mask].astype(int))


def test_blend_limits_alpha_zero_and_one():
    clean, mask = _clean(), _scratch_mask()
    generated = _clean(seed=5)
    rng = np.random.default_rng(1)
    assert np.array_equal(blend_defect(clean, generated, mask, 0.0, 1.0, 5.0, rng), clean)
    hard = blend_defect(clean, generated, mask, 1.0, 0.0, 0.0, rng)
    assert np.array_equal(hard[mask], generated[mask])
    assert np.array_equal(hard[~mask], clean[~mask])


def test_blend_float_images_and_noise_by_seed():
    clean = _clean().astype(np.float32) / 255
    mask = _scratch_mask()
    a = blend_defect(clean, clean * 0.5, mask, 0.9, 1.0, 4.0, np.random.default_rng(7))
    b = blend_defect(clean, clean * 0.5, mask, 0.9, 1.0, 4.0, np.random.default_rng(7))
    c = blend_defect(clean, clean * 0.5, mask, 0.9, 1.0, 4.0, np.random.default_rng(8))
    assert a.dtype == np.float32 and np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.min() >= 0 and a.max() <= 1


def test_blend_bad_input():
    clean, mask = _clean(), _scratch_mask()
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="alpha"):
        blend_defect(clean, clean, mask, 1.5, 1.0, 0.0, rng)
    with pytest.raises(ValueError, match="mask has shape"):
        blend_defect(clean, clean, mask[:4], 0.5, 1.0, 0.0, rng)
    with pytest.raises(ValueError, match="generated"):
        blend_defect(clean, clean[:4], mask, 0.5, 1.0, 0.0, rng)


@pytest.mark.parametrize("kind", ["scratch", "missing_weld"])
def test_procedural_range_and_determinism(kind):
    clean, mask = _clean(), _scratch_mask()
    a = procedural_defect(clean, mask, kind, np.random.default_rng(3))
    b = procedural_defect(clean, mask, kind, np.random.default_rng(3))
    c = procedural_defect(clean, mask, kind, np.random.default_rng(4))
    assert a.shape == clean.shape and a.dtype == np.uint8
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    as_float = procedural_defect(
        clean.astype(np.float32) / 255, mask, kind, np.random.default_rng(3)
    )
    assert as_float.dtype == np.float32 and as_float.min() >= 0 and as_float.max() <= 1


def test_procedural_polarity_and_missing_weld_is_darker():
    clean, mask = _clean(), _scratch_mask()
    rng = np.random.default_rng(0)
    bright = procedural_defect(clean, mask, "scratch", rng, contrast=0.4, polarity=1)
    dark = procedural_defect(clean, mask, "scratch", rng, contrast=0.4, polarity=-1)
    gap = procedural_defect(clean, mask, "missing_weld", rng)
    level = clean[mask].mean()
    assert bright[mask].mean() > level + 20
    assert dark[mask].mean() < level - 20
    assert gap[mask].mean() < level - 20
    # The shading survives: the left-to-right ramp of the clean image is still there.
    assert gap[:, :16].mean() < gap[:, -16:].mean()
    with pytest.raises(ValueError, match="scratch, missing_weld"):
        procedural_defect(clean, mask, "dent", rng)


@pytest.mark.parametrize("use_generator", [False, True])
def test_synthesize_changes_only_around_the_mask(use_generator):
    image = np.zeros((200, 300, 3), np.uint8) + _clean((200, 300))
    mask = np.zeros((200, 300), bool)
    mask[100:103, 120:180] = True
    generator = PatchGenerator(width=8) if use_generator else None
    out = synthesize_defect(image, mask, "scratch", np.random.default_rng(0), generator=generator)
    changed = np.any(out != image, axis=2)
    rows, cols = np.nonzero(changed)
    if not use_generator:
        assert changed[mask].mean() > 0.9
    if rows.size:
        assert rows.min() >= 100 - 14 and rows.max() <= 102 + 14
        assert cols.min() >= 120 - 14 and cols.max() <= 179 + 14
    assert np.array_equal(
        synthesize_defect(image, np.zeros_like(mask), "scratch", np.random.default_rng(0)), image
    )


# --------------------------------------------------------------------------- missing welds
PLATE, BEAD = 100, 230


def _bead_on_plate(shape=(40, 80)) -> tuple[np.ndarray, np.ndarray]:
    """A bright horizontal bead (rows 16-23) across a darker plate, and a missing-weld mask
    over the middle third of it (the bead resumes on both sides)."""
    rng = np.random.default_rng(1)
    image = np.full((*shape, 3), PLATE, np.float64) + rng.normal(0, 2, (*shape, 3))
    image[16:24] = BEAD + rng.normal(0, 2, (8, shape[1], 3))
    mask = np.zeros(shape, bool)
    mask[16:24, 28:52] = True
    return np.clip(image, 0, 255).astype(np.uint8), mask


def test_remove_bead_fills_the_mask_with_the_bare_plate():
    image, mask = _bead_on_plate()
    bare = remove_bead(image, mask, along=(1.0, 0.0))
    inside = bare[mask].astype(float)
    assert abs(inside.mean() - PLATE) < 6 and inside.max() < PLATE + 20
    # the bead's ends beside the gap are no source: the gap's end columns are bare too
    assert bare[16:24, 28].mean() < PLATE + 10 and bare[16:24, 51].mean() < PLATE + 10
    grown = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert np.array_equal(bare[~grown], image[~grown])
    assert np.array_equal(remove_bead(image, mask, along=(1.0, 0.0)), bare)  # no randomness
    # the default direction (the mask's long axis) is the seam here
    assert np.array_equal(remove_bead(image, mask), bare)
    as_float = remove_bead(image / 255.0, mask, along=(1.0, 0.0))
    assert as_float.dtype == np.float64 and np.allclose(as_float * 255, bare, atol=1)


def test_remove_bead_bad_input():
    image, mask = _bead_on_plate()
    with pytest.raises(ValueError, match="along"):
        remove_bead(image, mask, along=(0.0, 0.0))
    with pytest.raises(ValueError, match="grow_px"):
        remove_bead(image, mask, grow_px=-1)
    with pytest.raises(ValueError, match="mask has shape"):
        remove_bead(image, mask[:10])


@pytest.mark.parametrize("use_generator", [False, True])
def test_synthetic_missing_weld_shows_the_plate_not_the_bead(use_generator):
    """A painted missing weld has the bead taken out (the simulator leaves it out): the
    pixels under the mask are near the plate's brightness. The untrained generator is the
    identity, so with it the result is the blend base itself; without ``remove_bead``
    (the old behaviour) the bead stays."""
    image, mask = _bead_on_plate()
    torch.manual_seed(0)
    generator = PatchGenerator(8) if use_generator else None
    kwargs = {"generator": generator, "along": (1.0, 0.0)}
    new = synthesize_defect(
        image, mask, "missing_weld", np.random.default_rng(3), remove_bead=True, **kwargs
    )
    again = synthesize_defect(
        image, mask, "missing_weld", np.random.default_rng(3), remove_bead=True, **kwargs
    )
    assert np.array_equal(new, again)
    inside = new[mask].astype(float)
    assert abs(np.median(inside) - PLATE) < 0.25 * (BEAD - PLATE)
    assert np.quantile(inside, 0.95) < PLATE + 0.3 * (BEAD - PLATE)
    old = synthesize_defect(
        image, mask, "missing_weld", np.random.default_rng(3), generator=generator
    )
    assert np.quantile(old[mask].astype(float), 0.95) > PLATE + 0.3 * (BEAD - PLATE)
    # scratches are painted on the surface as it is
    scratch = synthesize_defect(
        image, mask, "scratch", np.random.default_rng(3), remove_bead=True, **kwargs
    )
    plain = synthesize_defect(image, mask, "scratch", np.random.default_rng(3), **kwargs)
    assert np.array_equal(scratch, plain)
