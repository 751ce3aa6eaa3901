"""The I/O edge: archive models, reading and validating archives, decoding images, writing files."""
