"""Statistical process control charts and run rules (pure)."""
