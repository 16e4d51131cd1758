"""raist.model."""
