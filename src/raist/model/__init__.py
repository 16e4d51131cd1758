"""raist.model: the RAIST network (paper Sec. III-C).

``graph`` holds the pure edge functions, ``layers`` the ST-GCN layer and masked batch norm,
``raist`` the network, its output and its analytic FLOP count, ``reuse`` forwards of clips
with nodes masked out that reuse the forward of the full clips.
"""

from raist.model.layers import EdgeFunction, MaskedBatchNorm, NodeTemporalConv, STGCNLayer
from raist.model.raist import RAIST, ModelOutput, flops_per_clip

__all__ = [
    "RAIST",
    "EdgeFunction",
    "MaskedBatchNorm",
    "ModelOutput",
    "NodeTemporalConv",
    "STGCNLayer",
    "flops_per_clip",
]
