"""Object-level attention selector: the agent a Stop/Go model attends to most is the risk object.

After Wang et al. 2019, "Deep Object-Centric Policies for Autonomous Driving" (ICRA), as the
RAIST paper's Table I uses it: a driving model with soft attention over the agents; the risk
object is the agent with the most attention at the key frame.

What it follows: an object-centric driving policy reads a global feature of the scene and one
pooled feature per detected object; a small network scores every object, the softmax of the
scores weighs the objects' features into one vector, and the policy acts on it beside the global
feature. As a risk-object baseline (Li et al. 2020, RAIST Table I) the policy is a Stop/Go
classifier and the selected object is the one with the largest attention weight.

Where this implementation had to choose:

- **Features**: the shared cached per-node features (``Batch.appearance``); node 0 (the ego's
  global video feature) is the global feature, nodes 1..N the objects. Each node's feature is
  embedded by one linear layer with ReLU into H = ``hidden_dim`` channels.
- **Scores**: additive attention conditioned on the global feature,
  ``l_tj = v . tanh(W_g g_t + W_o o_tj)``, at every frame t over the agents present at t.
  The weights are ``alpha_t = softmax_j(l_tj)``; a frame without agents has all weights 0.
- **Time**: the fused vector ``[g_t ; sum_j alpha_tj o_tj]`` of every frame goes through one
  LSTM; Stop/Go is read from its state at the last frame (the key frame of a clip).
- **Selection**: the scores written in the predictions are the weights alpha at the clip's key
  frame over the agents present there; the clip fires when P(Stop) >= delta (as RAIST's first
  stage) and names the agent of the largest weight. No intervention: attention only.
- H = 256 and no dropout by default (the sizes RAIST uses), since the reference gives none for
  these features. Positions, classes and the context are not read.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from raist.config import RiskConfig
from raist.data.batch import Batch, collate
from raist.data.clip import Clip
from raist.methods.spec import MethodSpec, NetworkSpec, StopGoOutput, check_network_inputs
from raist.risk.predictions import RiskPrediction

#: ``RiskPrediction.method`` of this method.
METHOD = "attention-selector"


@dataclass(frozen=True)
class AttentionSelectorConfig:
    """The attention selector's network (module docstring)."""

    input_dim: int = 256  # size of the per-node features a_i^t (set from the clips' features)
    hidden_dim: int = 256  # H: node embedding, attention and LSTM size
    dropout: float = 0.0  # before the Stop/Go classifier


class AttentionSelector(nn.Module):
    """Soft attention over the agents at every frame, an LSTM over frames, Stop/Go.

    Args:
        config: sizes.
    """

    def __init__(self, config: AttentionSelectorConfig = AttentionSelectorConfig()) -> None:  # noqa: B008
        super().__init__()
        self.config = config
        H = config.hidden_dim
        self.node_embed = nn.Linear(config.input_dim, H)
        self.w_global = nn.Linear(H, H, bias=False)  # W_g
        self.w_object = nn.Linear(H, H)  # W_o
        self.v = nn.Linear(H, 1, bias=False)
        self.lstm = nn.LSTM(2 * H, H, batch_first=True)
        self.dropout = nn.Dropout(config.dropout)
        self.classifier = nn.Linear(H, 2)

    def forward(self, batch: Batch) -> StopGoOutput:
        """Run the network on a collated ``Batch`` (see ``forward_tensors``)."""
        return self.forward_tensors(batch.appearance, batch.position, batch.mask,
                                    batch.vulnerable, batch.context, category=batch.category)

    def forward_tensors(
        self,
        appearance: Tensor,
        position: Tensor,
        mask: Tensor,
        vulnerable: Tensor,
        context: Tensor | None = None,
        *,
        category: Tensor | None = None,
        ego_pose: Tensor | None = None,
    ) -> StopGoOutput:
        """Stop/Go logits and the attention over the agents at every frame.

        ``position``, ``vulnerable``, ``context``, ``category`` and ``ego_pose`` are accepted
        for the common calling convention (``raist.methods.spec.StopGoNetwork``) and not read.

        Shape:
            appearance (B, D_in, T, V), mask (B, T, V) bool -> stop_logits (B, 2), attention
            (B, T, V): alpha_tj, 0 on the ego, absent agents and padding.
        """
        check_network_inputs("AttentionSelector", self.config.input_dim, appearance, mask)
        x = torch.where(mask[:, None], appearance, 0.0).permute(0, 2, 3, 1)  # (B, T, V, D)
        nodes = torch.relu(self.node_embed(x))  # (B, T, V, H)
        glob, objects = nodes[:, :, :1], nodes[:, :, 1:]  # (B, T, 1, H), (B, T, N, H)
        alpha = self.attention(glob, objects, mask[:, :, 1:])  # (B, T, N)
        pooled = (alpha[..., None] * objects).sum(dim=2)  # (B, T, H)
        fused = torch.cat([glob[:, :, 0], pooled], dim=2)  # (B, T, 2H)
        states, _ = self.lstm(fused)  # (B, T, H)
        logits = self.classifier(self.dropout(states[:, -1]))  # (B, 2)
        ego = alpha.new_zeros(*alpha.shape[:2], 1)  # (B, T, 1), also when N = 0
        attention = torch.cat([ego, alpha], dim=2)  # (B, T, V)
        return StopGoOutput(stop_logits=logits, attention=attention)

    def attention(self, glob: Tensor, objects: Tensor, present: Tensor) -> Tensor:
        """alpha_t = softmax over the present agents of ``v . tanh(W_g g_t + W_o o_tj)``.

        Shape:
            glob (B, T, 1, H), objects (B, T, N, H), present (B, T, N) bool -> (B, T, N);
            a frame without agents gets zeros.
        """
        logits = self.v(torch.tanh(self.w_global(glob) + self.w_object(objects)))  # (B,T,N,1)
        logits = logits.squeeze(3).masked_fill(~present, float("-inf"))  # (B, T, N)
        # a frame without agents: finite logits, so that neither alpha nor its gradient is NaN
        logits = torch.where(present.any(dim=2, keepdim=True), logits, 0.0)
        return torch.where(present, torch.softmax(logits, dim=2), 0.0)  # (B, T, N)


def identify(model: AttentionSelector, clips: Sequence[Clip], *, config: RiskConfig,
             seed: int = 0) -> list[RiskPrediction]:
    """P(Stop) of each clip and the agent of most attention at its key frame.

    Clips go in chunks of ``config.batch_size``; ``scores`` are the attention weights at the
    key frame of the agents present there; the clip fires when P(Stop) >= ``config.delta``.
    (``seed`` is unused.)
    """
    from raist.risk.intervention import decide

    if config.batch_size < 1:
        raise ValueError(f"RiskConfig.batch_size is a number of clips per forward >= 1, got "
                         f"{config.batch_size}")
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    outputs = []
    try:
        with torch.no_grad():
            for begin in range(0, len(clips), config.batch_size):
                chunk = clips[begin : begin + config.batch_size]
                outputs.append((chunk, model(collate(chunk).to(device))))
    finally:
        model.train(was_training)
    results: list[RiskPrediction] = []
    for chunk, out in outputs:
        assert out.attention is not None
        p_stop = torch.softmax(out.stop_logits, dim=1)[:, 1].cpu().tolist()
        attention = out.attention.cpu()  # (b, T, V)
        for c, clip in enumerate(chunk):
            kf = clip.key_frame
            rows = clip.tracks.present[:, kf].nonzero()[0].tolist()
            scores = {int(clip.tracks.track_ids[r]): float(attention[c, kf, r + 1])
                      for r in rows}
            results.append(decide(clip, p_stop[c], scores, (), config.delta, METHOD))
    return results


SPEC = MethodSpec(
    summary="Wang et al. 2019: Stop/Go with soft attention over the agents; most attention",
    trained_on="per-node appearance (Clip.features); Stop/Go labels",
    identify=identify,
    network=NetworkSpec(config=AttentionSelectorConfig, build=AttentionSelector,
                        tasks=("stop",)),
)
