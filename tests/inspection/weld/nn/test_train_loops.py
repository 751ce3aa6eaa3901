"""Training loops: a tiny overfit task, determinism, and the optional batch parts."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from inspection.weld.nn import (
    GanBatch,
    PatchDiscriminator,
    PatchGenerator,
    SegmentationBatch,
    create_model,
    deterministic,
    identity_grid,
    train_patch_gan,
    train_segmenter,
)


def _thin_line_task(n: int, seed: int, size: int = 64):
    """Noisy grey images with a 2 px bright line (scratch) and a dark block (missing weld)."""
    rng = np.random.default_rng(seed)
    images, labels = [], []
    for _ in range(n):
        image = rng.normal(0.5, 0.05, (size, size, 3))
        label = np.zeros((size, size), np.uint8)
        p0, p1 = rng.integers(0, size, 2), rng.integers(0, size, 2)
        cv2.line(label, (int(p0[0]), int(p0[1])), (int(p1[0]), int(p1[1])), 1, 2)
        r, c = rng.integers(8, size - 16, 2)
        block = label[r : r + 8, c : c + 12]
        block[block == 0] = 2
        image[label == 1] += 0.25
        image[label == 2] -= 0.25
        images.append(np.clip(image, 0, 1))
        labels.append(label)
    x = torch.tensor(np.stack(images), dtype=torch.float32).permute(0, 3, 1, 2)
    return x, torch.tensor(np.stack(labels), dtype=torch.int64)


def _iou(pred: torch.Tensor, truth: torch.Tensor, cls: int) -> float:
    inter = ((pred == cls) & (truth == cls)).sum().item()
    union = ((pred == cls) | (truth == cls)).sum().item()
    return inter / union


def test_segmenter_learns_thin_lines():
    x, y = _thin_line_task(8, seed=0)
    batches = [SegmentationBatch(x[:4], y[:4]), SegmentationBatch(x[4:], y[4:])]
    with deterministic(0):
        model = create_model("resnet-tiny", input_scale=1.0, mean=(0.5,) * 3, std=(0.1,) * 3)
    # One thread: OpenMP threads on a shared, busy CPU can be 10x slower than one.
    weights = torch.tensor([1.0, 3.0, 3.0])  # defects are ~5 % of the pixels
    history = train_segmenter(
        batches,
        model,
        epochs=40,
        lr=3e-3,
        class_weights=weights,
        single_thread=True,
        progress=False,
    )
    assert len(history) == 80
    assert history[-1]["loss"] < 0.2 * history[0]["loss"]
    assert not model.training
    with torch.inference_mode():
        pred = model(x).logits.argmax(dim=1)
    assert _iou(pred, y, 1) > 0.8
    assert _iou(pred, y, 2) > 0.8


def test_training_is_deterministic_with_a_seed():
    x, y = _thin_line_task(2, seed=1, size=32)
    runs = []
    for _ in range(2):
        with deterministic(5):
            model = create_model(
                "resnet-tiny", stem_width=4, widths=(8, 8), depths=(1, 1), decoder_channels=(8, 4)
            )
        history = train_segmenter(
            [(x, y)], model, epochs=3, seed=5, single_thread=True, progress=False
        )
        runs.append((history, [p.detach().clone() for p in model.parameters()]))
    assert runs[0][0] == runs[1][0]
    assert all(torch.equal(a, b) for a, b in zip(runs[0][1], runs[1][1], strict=True))


def test_deterministic_restores_global_state():
    threads = torch.get_num_threads()
    flag = torch.are_deterministic_algorithms_enabled()
    torch.manual_seed(123)
    expected = torch.rand(1)
    torch.manual_seed(123)
    with deterministic(0, single_thread=True):
        assert torch.get_num_threads() == 1
        torch.rand(5)
    assert torch.get_num_threads() == threads
    assert torch.are_deterministic_algorithms_enabled() == flag
    assert torch.equal(torch.rand(1), expected)


def test_dual_view_and_depth_terms_are_used():
    x, y = _thin_line_task(2, seed=2, size=32)
    model = create_model(
        "resnet-tiny",
        depth_head=True,
        stem_width=4,
        widths=(8, 8),
        depths=(1, 1),
        decoder_channels=(8, 4),
    )
    depth = torch.rand(2, 1, 32, 32)
    batch = {
        "image": x,
        "mask": y,
        "image_b": x.flip(-1),
        "grid_b_to_a": identity_grid(2, 32, 32),
        "visible_b": torch.ones(2, 32, 32),
        "depth": depth,
        "depth_mask": torch.ones(2, 1, 32, 32),
    }
    history = train_segmenter([batch], model, epochs=2, progress=False)
    assert history[0]["cv"] > 0 and history[0]["depth"] > 0
    assert history[0]["loss"] == pytest.approx(
        history[0]["ce"] + 0.1 * history[0]["cv"] + 0.5 * history[0]["depth"], rel=1e-5
    )


def test_bad_batches_are_named():
    model = create_model(
        "resnet-tiny", stem_width=4, widths=(8, 8), depths=(1, 1), decoder_channels=(8, 4)
    )
    x, y = _thin_line_task(1, seed=3, size=32)
    with pytest.raises(ValueError, match="one-shot iterator"):
        train_segmenter(iter([(x, y)]), model, epochs=2, progress=False)
    with pytest.raises(ValueError, match="batch 0 mask"):
        train_segmenter([(x, y[0])], model, progress=False)
    with pytest.raises(ValueError, match="unknown keys"):
        train_segmenter([{"image": x, "mask": y, "labels": y}], model, progress=False)
    with pytest.raises(ValueError, match="no image_b"):
        train_segmenter([{"image": x, "mask": y, "mask_b": y}], model, progress=False)
    with pytest.raises(ValueError, match="no batch"):
        train_segmenter([], model, progress=False)


def test_patch_gan_loop_runs_and_records_history():
    g = torch.Generator().manual_seed(0)
    clean = 0.5 + 0.05 * torch.randn(4, 3, 32, 32, generator=g)
    mask = torch.zeros(4, 1, 32, 32)
    mask[:, :, 14:17, 4:28] = 1
    real = clean + 0.3 * mask
    batches = [
        GanBatch(clean[:2], mask[:2], real[:2], mask[:2]),
        (clean[2:], mask[2:], real[2:], mask[2:]),
    ]
    with deterministic(0):
        gen, disc = PatchGenerator(width=8), PatchDiscriminator(width=8)
    before = [p.detach().clone() for p in gen.parameters()]
    history = train_patch_gan(batches, gen, disc, epochs=2, progress=False)
    assert [h["step"] for h in history] == [0, 1, 2, 3]
    assert all(np.isfinite(h["d_loss"]) and np.isfinite(h["g_loss"]) for h in history)
    assert any(not torch.equal(a, b) for a, b in zip(before, gen.parameters(), strict=True))
