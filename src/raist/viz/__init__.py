"""raist.viz."""
