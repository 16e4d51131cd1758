"""raist.train."""
