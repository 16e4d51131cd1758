"""raist.perception."""
