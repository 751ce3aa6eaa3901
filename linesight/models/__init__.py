"""Packaged model files: ``weld-default.pt``, the default weld segmentation network of
``linesight inspect`` (see docs/training.md for the command that reproduces it)."""
