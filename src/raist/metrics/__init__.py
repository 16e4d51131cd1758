"""raist.metrics."""
