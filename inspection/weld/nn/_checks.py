"""The one shape/dtype check every public function of :mod:`inspection.weld.nn` uses.

Modelled on kornia's ``KORNIA_CHECK_SHAPE``: the expected shape is written as a string of
dimension names (``"B 3 H W"``); a number must match exactly, a name matches any size, and a
name used twice must match the same size. The error names the argument, the expected and the
actual shape, and says how to fix the input.
"""

from __future__ import annotations

import torch

__all__ = ["check_shape", "check_same_batch"]


def check_shape(tensor: object, name: str, dims: str, hint: str = "") -> dict[str, int]:
    """Check that ``tensor`` is a ``torch.Tensor`` of the shape described by ``dims``.

    Parameters
    ----------
    tensor : object
        The value to check.
    name : str
        The argument's name, used in the error message.
    dims : str
        Space-separated dimension names, e.g. ``"B 3 H W"``. Digits must match exactly.
    hint : str
        How to fix a wrong input; appended to the error message.

    Returns
    -------
    sizes : dict of str to int
        The size bound to each named dimension (``{"B": 2, "H": 64, "W": 64}``), so that the
        caller can check that two arguments agree.

    Raises
    ------
    TypeError
        If ``tensor`` is not a tensor.
    ValueError
        If its shape does not match.
    """
    expected = dims.split()
    shown = "(" + ", ".join(expected) + ")"
    suffix = f"; {hint}" if hint else ""
    if not isinstance(tensor, torch.Tensor):
        raise TypeError(
            f"{name} must be a torch.Tensor of shape {shown}, got {type(tensor).__name__}{suffix}"
        )
    actual = tuple(tensor.shape)
    if len(actual) != len(expected):
        raise ValueError(
            f"{name} must have {len(expected)} dimensions {shown}, got shape {actual}{suffix}"
        )
    sizes: dict[str, int] = {}
    for dim, size in zip(expected, actual, strict=True):
        if dim.isdigit():
            if size != int(dim):
                raise ValueError(f"{name} must have shape {shown}, got shape {actual}{suffix}")
        elif sizes.setdefault(dim, size) != size:
            raise ValueError(
                f"{name} must have shape {shown} with equal sizes for {dim!r}, "
                f"got shape {actual}{suffix}"
            )
    return sizes


def check_same_batch(named: dict[str, dict[str, int]], dims: str = "B") -> None:
    """Check that several :func:`check_shape` results agree on the dimensions in ``dims``.

    Parameters
    ----------
    named : dict of str to dict
        Argument name -> the sizes :func:`check_shape` returned for it.
    dims : str
        Space-separated dimension names that must agree across all arguments.
    """
    for dim in dims.split():
        seen = {arg: sizes[dim] for arg, sizes in named.items() if dim in sizes}
        if len(set(seen.values())) > 1:
            listed = ", ".join(f"{arg}: {size}" for arg, size in seen.items())
            raise ValueError(f"arguments disagree on dimension {dim!r} ({listed})")
