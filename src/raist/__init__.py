"""raist: risk-aware driving-scene understanding with spatio-temporal traffic graphs (RAIST)."""

__version__ = "0.1.0"
