"""Small models and inputs shared by the model tests."""

from __future__ import annotations

import torch

from raist.config import ModelConfig
from raist.model import RAIST


def tiny_config(**overrides: object) -> ModelConfig:
    base = dict(input_dim=8, hidden_dim=8, pos_embed_dim=3, fourier_features=4,
                fourier_sigma=1.0, distance_threshold=6.0, num_layers=2, num_goals=3,
                num_causes=4)
    base.update(overrides)
    return ModelConfig(**base)  # type: ignore[arg-type]


def tiny_model(seed: int = 0, **overrides: object) -> RAIST:
    torch.manual_seed(seed)
    return RAIST(tiny_config(**overrides))


def random_inputs(
    B: int = 2, D: int = 8, T: int = 5, V: int = 5, seed: int = 0, spread: float = 3.0
) -> dict[str, torch.Tensor]:
    """Random tensors in the Batch layout; node 0 is the ego (present, origin), turning."""
    gen = torch.Generator().manual_seed(seed)
    appearance = torch.randn(B, D, T, V, generator=gen)
    position = torch.randn(B, 3, T, V, generator=gen) * spread
    mask = torch.rand(B, T, V, generator=gen) > 0.25
    mask[:, :, 0] = True
    mask[:, 0, :] = True
    vulnerable = torch.rand(B, V, generator=gen) > 0.5
    vulnerable[:, 0] = False
    vulnerable[:, 1:2] = True
    vulnerable[:, 2:3] = False
    position[:, :, :, 0] = 0.0
    appearance = appearance * mask[:, None]
    position = position * mask[:, None]
    context = torch.randn(B, D, T, generator=gen)
    category = torch.randint(0, 6, (B, V), generator=gen)
    category[:, 0] = -1
    ego_pose = torch.randn(B, T, 3, generator=gen) * torch.tensor([1.0, 4.0, 0.3])  # x, z, yaw
    ego_pose[:, -1] = 0.0  # the key frame is the origin
    return dict(appearance=appearance, position=position, mask=mask, vulnerable=vulnerable,
                context=context, category=category, ego_pose=ego_pose)
