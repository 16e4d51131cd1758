"""raist.features: video backbones + ROIAlign (a_i^t, ego), static-scene context c^t, the cache.

Typical use::

    from raist.features import FeatureConfig, build_extractor

    extractor = build_extractor(FeatureConfig(backbone="small", weights=None), cache_dir="cache")
    clips = extractor.with_features(clips)  # copies with clip.features filled

Feature sizes D (the network projects ``input_dim`` -> 256 when they differ): ``s3d`` 480,
``small`` 64 (``SmallVideoCNN(channels=...)``: the last width), ``mobilenetv2`` 96; the context
c^t is projected to the backbone's D so that ``a * c`` matches.
"""

from raist.features.backbones import (
    BACKBONES,
    DEFAULT_WEIGHTS,
    S3DBackbone,
    SmallVideoCNN,
    VideoBackbone,
    WeightsUnavailableError,
    get_backbone,
    pool_features,
    time_index,
)
from raist.features.cache import FeatureExtractor, build_extractor, clip_fingerprint
from raist.features.config import FeatureConfig
from raist.features.context import (
    ContextEncoder,
    Inpainter,
    agent_masks,
    inpaint_clip,
    opencv_inpainter,
)
from raist.features.mobilenet import MobileNetV2Backbone, causal_mean

__all__ = [
    "BACKBONES",
    "DEFAULT_WEIGHTS",
    "ContextEncoder",
    "FeatureConfig",
    "FeatureExtractor",
    "Inpainter",
    "MobileNetV2Backbone",
    "S3DBackbone",
    "SmallVideoCNN",
    "VideoBackbone",
    "WeightsUnavailableError",
    "agent_masks",
    "build_extractor",
    "causal_mean",
    "clip_fingerprint",
    "get_backbone",
    "inpaint_clip",
    "opencv_inpainter",
    "pool_features",
    "time_index",
]
