"""raist.risk."""
