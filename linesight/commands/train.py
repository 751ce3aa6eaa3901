"""``linesight train ARCHIVE --out MODEL_DIR``: train the weld segmentation network."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import typer


def _synthetic_settings(
    far_share: float | None, far_min_cos: float | None, keep_bead: bool = False
):
    """The synthetic-defect settings with the CLI's overrides; None when there are none."""
    from dataclasses import replace

    from inspection.weld.training import SyntheticSettings

    changes = {}
    if far_share is not None:
        changes["window_start_share"] = float(far_share)
    if far_min_cos is not None:
        changes["window_min_cos_incidence"] = float(far_min_cos)
    if keep_bead:
        changes["remove_bead"] = False
    return replace(SyntheticSettings(), **changes) if changes else None


def _crop(value: str | None) -> tuple[int, int] | None:
    if value is None:
        return None
    try:
        rows, cols = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise typer.BadParameter(f"{value!r} is not ROWSxCOLS, e.g. 128x256") from None
    return rows, cols


def train(
    archive: Path = typer.Argument(..., help="Capture archive with labels/ (archive-v1)."),
    out: Path = typer.Option(
        ..., "--out", help="Model folder to write (model.pt, model_card.json, ...)."
    ),
    date: list[str] = typer.Option(
        None, "--days", "--date", help="Only this day (YYYY-MM-DD); repeatable."
    ),
    station: list[str] = typer.Option(None, "--station", help="Only this station id; repeatable."),
    epochs: int = typer.Option(None, "--epochs", min=1, help="Epochs (default 12)."),
    seed: int = typer.Option(
        None, "--seed", help="Random seed (default 0): same seed, same model."
    ),
    architecture: str = typer.Option(
        None, "--architecture", help="Network size: resnet-tiny (default) or resnet-small."
    ),
    scale: float = typer.Option(
        None, "--scale", help="Processing scale of the weld windows (default 0.5)."
    ),
    batch_size: int = typer.Option(
        None, "--batch-size", min=1, help="Crop pairs per step (default 8)."
    ),
    crop: str = typer.Option(
        None, "--crop", help="Crop ROWSxCOLS at the processing scale (default 128x256)."
    ),
    crops_per_capture: int = typer.Option(
        None, "--crops-per-capture", min=1, help="Crop pairs per capture per epoch (default 4)."
    ),
    lr: float = typer.Option(
        None, "--lr", help="AdamW learning rate (default 3e-3, cosine decay)."
    ),
    lambda_cv: float = typer.Option(
        None, "--lambda-cv", help="Weight of the cross-view term, Eq. 4 (default 0.1)."
    ),
    lambda_depth: float = typer.Option(
        None, "--lambda-depth", help="Weight of the depth loss (default 0.5)."
    ),
    lambda_dice: float = typer.Option(
        None,
        "--lambda-dice",
        help="Weight of the soft Dice term of the defect classes (default 0: the paper's loss).",
    ),
    defect_bias: float = typer.Option(
        None,
        "--defect-bias",
        help="Probability of centring a crop on a defect pixel (default 0.6).",
    ),
    no_cross_view: bool = typer.Option(
        False, "--no-cross-view", help="Leave out Eq. 4 (the paper's per-view baseline)."
    ),
    no_synthetic: bool = typer.Option(False, "--no-synthetic", help="No synthetic defects."),
    no_depth: bool = typer.Option(False, "--no-depth", help="No monocular depth head."),
    defective_share: float = typer.Option(
        None,
        "--defective-share",
        help="Target defective share of captures after augmentation (default 0.30, the paper's 70/30).",
    ),
    synthetic_captures: int = typer.Option(
        None,
        "--synthetic-captures",
        min=0,
        help="Add exactly this many synthetic captures (overrides --defective-share).",
    ),
    far_scratch_share: float = typer.Option(
        None,
        "--far-scratch-share",
        help="Share of synthetic scratches that start anywhere a window sees, not only "
        "near a seam (default 0.3).",
    ),
    far_min_cos: float = typer.Option(
        None,
        "--far-min-cos",
        help="Those starts only where a window sees the surface within arccos of this "
        "of its normal (default 0.25, 75.5 deg; 0.15 reaches the top view's front face).",
    ),
    keep_bead: bool = typer.Option(
        False,
        "--keep-bead",
        help="Paint synthetic missing welds over the intact bead (darkened), as every model "
        "up to weld-net-6dc3edd12979 did; by default the bead is taken out under the mask.",
    ),
    seam_prior: bool = typer.Option(
        False,
        "--seam-prior",
        help="Give the network the CAD seam prior (nearness of each pixel's CAD point to a "
        "weld seam) as a fourth input channel.",
    ),
    gan_steps: int = typer.Option(
        None,
        "--gan-steps",
        min=0,
        help="Patch-GAN steps per defect class (default 300; 0 = procedural appearance).",
    ),
    val_fraction: float = typer.Option(
        None,
        "--val-fraction",
        help="Share of captures held out for the model card metrics (default 0.1).",
    ),
    max_captures: int = typer.Option(
        None, "--max-captures", min=1, help="Use at most this many labelled captures."
    ),
    tune_archive: Path = typer.Option(
        None,
        "--tune-archive",
        help="Another labelled archive to tune the decision on, with the held-out captures "
        "(never trained on).",
    ),
    decision_only: Path = typer.Option(
        None,
        "--decision-only",
        help="Do not train: re-tune the decision of this checkpoint on ARCHIVE's held-out "
        "captures (and --tune-archive); same weights.",
    ),
    threads: int = typer.Option(None, "--threads", min=1, help="Torch threads (default: torch's)."),
    single_thread: bool = typer.Option(
        False, "--single-thread", help="One thread: bit-identical checkpoints for a seed."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bars or messages."),
) -> None:
    """Train the weld network on a labelled archive (plus synthetic defects); write MODEL_DIR."""
    import torch

    from inspection.io.archive import ArchiveError
    from linesight.training import (
        TrainingError,
        config_from_options,
        retune_decision,
        train_from_archive,
        write_model_dir,
    )

    if threads is not None:
        torch.set_num_threads(threads)
    try:
        config = config_from_options(
            architecture=architecture,
            scale=scale,
            depth_head=False if no_depth else None,
            epochs=epochs,
            batch_size=batch_size,
            crop=_crop(crop),
            crops_per_capture=crops_per_capture,
            lr=lr,
            lambda_cv=lambda_cv,
            lambda_depth=lambda_depth,
            lambda_dice=lambda_dice,
            defect_bias=defect_bias,
            cross_view=False if no_cross_view else None,
            synthetic=False if no_synthetic else None,
            defective_share=defective_share,
            synthetic_captures=synthetic_captures,
            synthetic_settings=_synthetic_settings(far_scratch_share, far_min_cos, keep_bead),
            gan_steps=gan_steps,
            val_fraction=val_fraction,
            seed=seed,
            single_thread=True if single_thread else None,
            seam_prior=True if seam_prior else None,
        )
    except (TypeError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None

    def log(message: str) -> None:
        if not quiet:
            typer.echo(message, err=True)

    command = shlex.join(["linesight", *sys.argv[1:]])
    if decision_only is not None:
        try:
            result = retune_decision(decision_only, archive, tune_archive=tune_archive, log=log)
            paths = write_model_dir(out, result, command=command)
        except (ArchiveError, TrainingError, KeyError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        decision = result.card["decision"]
        typer.echo(
            f"re-tuned the decision of {result.card.get('version')}: multipliers "
            f"{decision['class_multipliers']}, smallest component {decision['min_component_px']} "
            f"px, lowest peak {decision['min_component_peak']} -> {paths['model']}"
        )
        return
    try:
        result = train_from_archive(
            archive,
            config,
            days=date or None,
            stations=station or None,
            max_captures=max_captures,
            tune_archive=tune_archive,
            progress=not quiet,
            log=log,
        )
        paths = write_model_dir(out, result, command=command)
    except (ArchiveError, TrainingError, KeyError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    card = result.card
    val = (card.get("metrics") or {}).get("validation") or {}
    typer.echo(
        f"trained {card['version']} on {card['data']['train_captures']} captures "
        f"(+{card['data']['synthetic_captures']} synthetic) in {result.timings['total_s']:.0f} s "
        f"({result.timings['cpu_s']:.0f} s CPU)"
        + (f"; validation mIoU {val['miou']:.3f}" if val.get("miou") is not None else "")
        + f" -> {paths['model']}"
    )


def register(app: typer.Typer, simulate_app: typer.Typer) -> None:
    app.command("train")(train)
