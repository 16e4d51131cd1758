"""raist.features."""
