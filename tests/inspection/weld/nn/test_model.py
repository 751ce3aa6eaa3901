"""The shared model tester: every registered architecture (and the depth-head variant) at
64x64-sized inputs on CPU."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from inspection.weld.nn import (
    ARCHITECTURES,
    CLASS_NAMES,
    WeldNet,
    available_architectures,
    create_model,
    deterministic,
    load_model,
    predict,
    predict_mask,
    predict_proba,
    save_checkpoint,
)

CONFIGS = [(name, False) for name in sorted(ARCHITECTURES)] + [("resnet-tiny", True)]
IDS = [f"{name}{'+depth' if depth else ''}" for name, depth in CONFIGS]


@pytest.fixture(params=CONFIGS, ids=IDS)
def model(request) -> WeldNet:
    name, depth = request.param
    torch.manual_seed(0)
    net = create_model(name, depth_head=depth, mean=(0.4, 0.5, 0.6), std=(0.2, 0.25, 0.3))
    # Give BatchNorm non-trivial running statistics, as a trained model has.
    with torch.no_grad():
        for module in net.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.running_mean.uniform_(-0.1, 0.1)
                module.running_var.uniform_(0.5, 1.5)
    return net.eval()


@pytest.mark.parametrize("shape", [(2, 3, 64, 64), (1, 3, 37, 53), (1, 3, 1, 1), (3, 3, 17, 100)])
def test_output_shapes_for_any_size(model, shape):
    out = model(torch.rand(shape))
    assert out.logits.shape == (shape[0], 3, *shape[2:])
    assert out.logits.dtype == torch.float32
    if model.depth_head is None:
        assert out.depth is None
    else:
        assert out.depth.shape == (shape[0], 1, *shape[2:])


def test_gradients_reach_every_parameter(model):
    # The last BatchNorm of each residual branch is zero-initialised, which blocks the
    # gradient to the conv before it on the very first step; give those a value first.
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.weight.uniform_(0.5, 1.5)
    model.train()
    out = model(torch.rand(2, 3, 64, 64))
    target = torch.randint(0, 3, (2, 64, 64))
    loss = torch.nn.functional.cross_entropy(out.logits, target)
    if out.depth is not None:
        loss = loss + out.depth.square().mean()
    loss.backward()
    for name, parameter in model.named_parameters():
        assert parameter.grad is not None, name
        assert torch.count_nonzero(parameter.grad) > 0, name


def test_eval_is_deterministic_and_batch_independent(model):
    x = torch.rand(3, 3, 64, 64)
    with torch.inference_mode():
        first = model(x).logits
        again = model(x).logits
        alone = model(x[1:2]).logits
    assert torch.equal(first, again)
    torch.testing.assert_close(alone, first[1:2], rtol=1e-5, atol=1e-5)


def test_predict_proba_matches_module(model):
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (45, 70, 3), dtype=np.uint8)
    proba = predict_proba(model, image, scale=1.0)
    x = torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255.0
    with torch.no_grad():
        expected = model(x).logits.softmax(dim=1)[0].numpy()
    assert proba.shape == (3, 45, 70) and proba.dtype == np.float32
    np.testing.assert_allclose(proba, expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(proba.sum(axis=0), 1.0, atol=1e-5)


def test_checkpoint_round_trip_through_bytes(model):
    card = {"version": "2024.06-a", "data": {"captures": 12}, "metrics": {"miou": 0.5}}
    buffer = io.BytesIO()
    torch.save(save_checkpoint(model, model_card=card), buffer)
    buffer.seek(0)
    restored = load_model(torch.load(buffer, weights_only=True))
    x = torch.rand(2, 3, 40, 48)
    with torch.inference_mode():
        a, b = model(x), restored(x)
    assert torch.equal(a.logits, b.logits)
    if a.depth is not None:
        assert torch.equal(a.depth, b.depth)
    assert restored.class_names == CLASS_NAMES
    assert restored.architecture == model.architecture
    assert restored.model_card["version"] == "2024.06-a"
    assert restored.model_card["metrics"] == {"miou": 0.5}
    torch.testing.assert_close(restored.normalize.mean, torch.tensor([0.4, 0.5, 0.6]))
    assert not restored.training


def test_predict_batches_views_like_single_calls(model):
    rng = np.random.default_rng(2)
    top = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
    edge = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
    odd = rng.integers(0, 256, (33, 50, 3), dtype=np.uint8)
    both = predict(model, [top, edge, odd])
    for image, result in zip([top, edge, odd], both, strict=True):
        single = predict(model, [image])[0]
        np.testing.assert_allclose(result.proba, single.proba, rtol=1e-5, atol=1e-5)
        assert result.proba.shape == (3, *image.shape[:2])
        assert (result.depth is None) == (model.depth_head is None)
        if result.depth is not None:
            assert result.depth.shape == image.shape[:2]


def test_tiled_prediction_is_close_to_whole_image(model):
    image = np.random.default_rng(3).integers(0, 256, (96, 200, 3), dtype=np.uint8)
    whole = predict_proba(model, image, scale=1.0)
    tiled = predict_proba(model, image, scale=1.0, tile_size=(64, 96), tile_overlap=32)
    one_tile = predict_proba(model, image, scale=1.0, tile_size=(128, 256))
    np.testing.assert_allclose(one_tile, whole, atol=1e-6)
    assert np.abs(tiled - whole).mean() < 0.01
    np.testing.assert_allclose(tiled.sum(axis=0), 1.0, atol=1e-5)


def test_predict_mask_labels_and_training_mode_restored(model):
    model.train()
    image = np.random.default_rng(4).integers(0, 256, (30, 41, 3), dtype=np.uint8)
    mask = predict_mask(model, image)
    assert mask.shape == (30, 41) and mask.dtype == np.uint8
    assert set(np.unique(mask)) <= {0, 1, 2}
    assert model.training


def test_registry_error_lists_valid_names():
    with pytest.raises(KeyError) as info:
        create_model("resnet-huge")
    for name in available_architectures():
        assert name in str(info.value)


def test_unknown_override_is_refused():
    with pytest.raises(TypeError, match="stem_widht"):
        create_model("resnet-tiny", stem_widht=4)


def test_bad_input_errors_say_how_to_fix():
    net = create_model(
        "resnet-tiny", stem_width=4, widths=(4, 8), depths=(1, 1), decoder_channels=(8, 4)
    )
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        net(torch.rand(1, 1, 32, 32))
    with pytest.raises(TypeError, match="divide uint8 by 255"):
        net(torch.zeros(1, 3, 32, 32, dtype=torch.uint8))
    with pytest.raises(ValueError, match=r"images\[0\].*uint8"):
        predict_proba(net, np.zeros((8, 8), np.uint8))


def test_custom_sizes_and_stride():
    net = create_model(
        "resnet-tiny", stem_width=4, widths=(4, 8), depths=(1, 2), decoder_channels=(8, 4)
    )
    assert net.output_stride == 4
    assert net(torch.rand(1, 3, 10, 7)).logits.shape == (1, 3, 10, 7)


def test_load_model_rejects_broken_checkpoints():
    net = create_model(
        "resnet-tiny", stem_width=4, widths=(4, 8), depths=(1, 1), decoder_channels=(8, 4)
    )
    state = save_checkpoint(net)
    with pytest.raises(ValueError, match="format"):
        load_model({**state, "format": "something/2"})
    with pytest.raises(ValueError, match="missing field"):
        load_model({k: v for k, v in state.items() if k != "state_dict"})
    with pytest.raises(ValueError, match="does not fit"):
        load_model({**state, "kwargs": {**state["kwargs"], "widths": [4, 16]}})
    with pytest.raises(ValueError, match="normalization.mean"):
        load_model(
            {
                **state,
                "normalization": {"mean": [0.0, 0.0, 0.0], "std": state["normalization"]["std"]},
            }
        )
    with pytest.raises(TypeError, match="model_card.data"):
        save_checkpoint(net, model_card={"data": np.zeros(2)})


def test_default_checkpoint_is_small():
    buffer = io.BytesIO()
    torch.save(save_checkpoint(create_model()), buffer)
    assert buffer.tell() < 4 * 2**20


def test_registry_decoder_ends_signed_and_old_checkpoints_keep_their_relu():
    net = create_model()
    last = net.decoder.blocks[-1].conv2
    assert not any(isinstance(m, torch.nn.ReLU) for m in last)
    assert all(any(isinstance(m, torch.nn.ReLU) for m in b.conv2) for b in net.decoder.blocks[:-1])
    with torch.no_grad():
        feature = net.decoder(net.encoder(net.normalize(torch.rand(1, 3, 32, 32))))
    assert (feature < 0).any()  # the heads see a signed feature
    # A checkpoint written before the option (no key in kwargs) rebuilds with the ReLU.
    state = save_checkpoint(create_model(decoder_output_relu=True))
    old = {
        **state,
        "kwargs": {k: v for k, v in state["kwargs"].items() if k != "decoder_output_relu"},
    }
    restored = load_model(old)
    assert restored.config["decoder_output_relu"] is True
    assert isinstance(restored.decoder.blocks[-1].conv2[-1], torch.nn.ReLU)
    # Same parameters either way: the option only removes an activation.
    assert set(state["state_dict"]) == set(save_checkpoint(net)["state_dict"])


def test_seam_prior_channel_changes_the_output_and_round_trips():
    with deterministic(1):
        net = create_model(prior_channels=1, input_scale=1.0).eval()
    assert net.in_channels == 4 and net.encoder.stem[0][0].in_channels == 4
    image = np.random.default_rng(0).integers(0, 256, (32, 48, 3), dtype=np.uint8)
    rgb = torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255.0
    near, far = torch.ones(1, 1, 32, 48), torch.zeros(1, 1, 32, 48)
    with torch.inference_mode():
        a = net(torch.cat([rgb, near], 1)).logits
        b = net(torch.cat([rgb, far], 1)).logits
    assert a.shape == (1, 3, 32, 48) and not torch.allclose(a, b)  # the prior reaches the logits
    with pytest.raises(ValueError, match="prior map"):
        net(rgb)  # RGB alone is refused, saying what is missing
    restored = load_model(save_checkpoint(net))
    assert restored.prior_channels == 1
    with torch.inference_mode():
        assert torch.equal(restored(torch.cat([rgb, near], 1)).logits, a)
    # predict takes the prior on the network's input grid (after the scale) and checks it
    got = predict(net, [image], scale=1.0, priors=[np.ones((32, 48), np.float32)])[0].proba
    ref = a[0].softmax(0).numpy()
    np.testing.assert_allclose(got, ref, atol=1e-5)
    with pytest.raises(ValueError, match="pass priors"):
        predict(net, [image])
    with pytest.raises(ValueError, match=r"needs \(1, 16, 24\)"):
        predict(net, [image], scale=0.5, priors=[np.ones((32, 48), np.float32)])
    plain = create_model()
    assert plain.prior_channels == 0 and plain.encoder.stem[0][0].in_channels == 3
    with pytest.raises(ValueError, match="RGB only"):
        predict(plain, [image], priors=[np.ones((16, 24), np.float32)])
    # checkpoints written before the option (no key) rebuild RGB-only
    state = save_checkpoint(plain)
    old = {**state, "kwargs": {k: v for k, v in state["kwargs"].items() if k != "prior_channels"}}
    assert load_model(old).prior_channels == 0
