"""One module per ``linesight`` command; each defines ``register(app, simulate_app)``."""
