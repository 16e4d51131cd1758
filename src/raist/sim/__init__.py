"""raist.sim."""
