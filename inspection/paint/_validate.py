"""Shape and dtype checks shared by every stage of the paint core.

One helper per kind of input, each raising a :class:`ValueError` that names the argument,
says what was expected and what was received, and how to fix it (the kornia habit: check
on entry, once, with one shared helper).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["check_axis", "check_image", "check_images", "check_shifts", "check_same_shape"]

_FRINGE_DTYPES = (np.uint8, np.uint16)


def check_axis(axis: str) -> str:
    """Return ``axis`` if it is ``"x"`` or ``"y"`` (archive-v1 ``pattern.axis``), else raise."""
    if axis not in ("x", "y"):
        raise ValueError(
            f"axis: expected 'x' or 'y' (the image axis along which the fringes vary), got {axis!r}"
        )
    return axis


def check_image(image: np.ndarray, name: str = "image", *, dtypes=None) -> np.ndarray:
    """Check that ``image`` is a 2-D array (one channel), optionally of one of ``dtypes``.

    Parameters
    ----------
    image : ndarray of shape (H, W)
        The array to check.
    name : str
        How the argument is named in the error message.
    dtypes : tuple of numpy dtypes, optional
        The accepted dtypes; any dtype when omitted.

    Returns
    -------
    ndarray
        ``image`` itself (no copy).
    """
    if not isinstance(image, np.ndarray):
        raise ValueError(f"{name}: expected a numpy array, got {type(image).__name__}")
    if image.ndim != 2:
        raise ValueError(
            f"{name}: expected a one-channel image of shape (H, W), got shape {image.shape}; "
            "deflectometry images have one channel (convert colour images to grey first)"
        )
    if image.shape[0] < 2 or image.shape[1] < 2:
        raise ValueError(f"{name}: image of shape {image.shape} is too small (need at least 2x2)")
    if dtypes is not None and image.dtype not in dtypes:
        allowed = ", ".join(np.dtype(d).name for d in dtypes)
        raise ValueError(f"{name}: expected dtype {allowed}, got {image.dtype}")
    return image


def check_same_shape(arrays: Sequence[np.ndarray], names: Sequence[str]) -> tuple[int, int]:
    """Check that all ``arrays`` share the shape of the first; return that shape."""
    shape = arrays[0].shape
    for a, n in zip(arrays[1:], names[1:], strict=True):
        if a.shape != shape:
            raise ValueError(f"{n}: shape {a.shape} differs from {names[0]} shape {shape}")
    return shape


def check_images(images: Sequence[np.ndarray], name: str = "images") -> list[np.ndarray]:
    """Check a fringe-image stack: >= 3 one-channel uint8/uint16 images of one shape and dtype.

    Returns
    -------
    list of ndarray of shape (H, W), uint8 or uint16
        The images as C-contiguous arrays (a copy only where the input was not contiguous).
    """
    if isinstance(images, np.ndarray) and images.ndim == 3:
        images = list(images)
    images = list(images)
    if len(images) < 3:
        raise ValueError(
            f"{name}: phase-shifting needs at least 3 images (one per known phase shift), "
            f"got {len(images)}"
        )
    out = []
    for i, im in enumerate(images):
        check_image(im, f"{name}[{i}]", dtypes=_FRINGE_DTYPES)
        out.append(np.ascontiguousarray(im))
    check_same_shape(out, [f"{name}[{i}]" for i in range(len(out))])
    for i, im in enumerate(out[1:], start=1):
        if im.dtype != out[0].dtype:
            raise ValueError(
                f"{name}[{i}]: dtype {im.dtype} differs from {name}[0] dtype {out[0].dtype}"
            )
    return out


def check_shifts(phase_shifts_rad: Sequence[float], n_images: int | None = None) -> np.ndarray:
    """Check a phase-shift schedule: >= 3 finite shifts in radians, one per image.

    Returns
    -------
    ndarray of shape (N,), float64
        The shifts in radians.
    """
    shifts = np.asarray(phase_shifts_rad, dtype=np.float64)
    if shifts.ndim != 1:
        raise ValueError(
            f"phase_shifts_rad: expected a flat sequence of numbers, got shape {shifts.shape}"
        )
    if shifts.size < 3:
        raise ValueError(
            f"phase_shifts_rad: phase-shifting needs at least 3 known shifts, got {shifts.size}"
        )
    if not np.all(np.isfinite(shifts)):
        raise ValueError(f"phase_shifts_rad: shifts must be finite numbers, got {shifts.tolist()}")
    if n_images is not None and shifts.size != n_images:
        raise ValueError(
            f"phase_shifts_rad: {shifts.size} shifts but {n_images} images; give one shift per image, "
            "in the order the images were captured"
        )
    return shifts
