"""Dual-view battery-module weld inspection: cameras, CAD, segmentation and 3-D lifting."""
