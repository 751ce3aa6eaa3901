"""linesight: batch re-inspection and SPC for inline surface inspection."""

__version__ = "0.1.0"
