"""raist.viz: pictures of clips and runs."""

from raist.viz.show import show_clip

__all__ = ["show_clip"]
