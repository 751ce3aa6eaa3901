"""Weld segmentation network, its losses, monocular depth and the defect-appearance GAN.

Pure torch (CPU) modules: tensors and arrays in, tensors and arrays out; no files. See
docs/network.md for the architecture, measured sizes and speeds, and the equations.

Main entry points::

    model = create_model("resnet-tiny", mean=mean, std=std)      # registry + factory
    history = train_segmenter(batches, model)                     # Eq. 3 + Eq. 4
    state = save_checkpoint(model, model_card={...})              # torch.save(state, f)
    model = load_model(torch.load(f, weights_only=True))
    top, edge = predict(model, [top_roi, edge_roi])               # batched views
"""

from inspection.weld.nn.appearance import (
    blend_defect,
    procedural_defect,
    remove_bead,
    synthesize_defect,
)
from inspection.weld.nn.depth import (
    DepthAlignment,
    align_scale_shift,
    aligned_depth_l1,
    depth_sample_weight,
)
from inspection.weld.nn.gan import (
    GanBatch,
    PatchDiscriminator,
    PatchGenerator,
    discriminator_loss,
    gan_train_step,
    generate_defect,
    generator_adversarial_loss,
    low_frequency_l1,
    outside_mask_l1,
)
from inspection.weld.nn.infer import Prediction, predict, predict_mask, predict_proba
from inspection.weld.nn.losses import (
    IGNORE_INDEX,
    CrossViewKL,
    LossTerms,
    PixelCrossEntropy,
    cross_view_kl,
    identity_grid,
    pixel_cross_entropy,
    pixel_to_grid,
    segmentation_objective,
    soft_dice_loss,
    warp_to_view,
)
from inspection.weld.nn.model import (
    ARCHITECTURES,
    CHECKPOINT_FORMAT,
    CLASS_NAMES,
    NetworkOutput,
    WeldNet,
    available_architectures,
    create_model,
    load_model,
    save_checkpoint,
)
from inspection.weld.nn.normalize import Normalize, channel_stats, normalize_rgb
from inspection.weld.nn.preprocess import downscale_labels, image_to_tensor, resize_rgb
from inspection.weld.nn.train_loops import (
    SegmentationBatch,
    deterministic,
    train_patch_gan,
    train_segmenter,
)

__all__ = [
    "ARCHITECTURES",
    "CHECKPOINT_FORMAT",
    "CLASS_NAMES",
    "IGNORE_INDEX",
    "CrossViewKL",
    "DepthAlignment",
    "GanBatch",
    "LossTerms",
    "NetworkOutput",
    "Normalize",
    "PatchDiscriminator",
    "PatchGenerator",
    "PixelCrossEntropy",
    "Prediction",
    "SegmentationBatch",
    "WeldNet",
    "align_scale_shift",
    "aligned_depth_l1",
    "available_architectures",
    "blend_defect",
    "channel_stats",
    "create_model",
    "cross_view_kl",
    "depth_sample_weight",
    "deterministic",
    "downscale_labels",
    "discriminator_loss",
    "gan_train_step",
    "generate_defect",
    "generator_adversarial_loss",
    "identity_grid",
    "image_to_tensor",
    "load_model",
    "low_frequency_l1",
    "normalize_rgb",
    "outside_mask_l1",
    "pixel_cross_entropy",
    "pixel_to_grid",
    "predict",
    "predict_mask",
    "predict_proba",
    "procedural_defect",
    "remove_bead",
    "resize_rgb",
    "save_checkpoint",
    "segmentation_objective",
    "soft_dice_loss",
    "synthesize_defect",
    "train_patch_gan",
    "train_segmenter",
    "warp_to_view",
]
