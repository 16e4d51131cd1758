"""Li et al. 2020, "Who Make Drivers Stop?": the RAIST paper's strongest baseline.

C. Li, S. H. Chan and Y.-T. Chen, "Who Make Drivers Stop? Towards Driver-centric Risk
Assessment: Risk Object Identification via Causal Inference", IROS 2020.

What it follows (the paper and its public research code):

- **Per-object features.** Every object of a frame has an appearance feature pooled from its box
  (RoIAlign on a frame backbone), and the ego has the feature of the whole frame (its "box" is
  the image). Here these are the cached per-node features that RAIST reads
  (``Clip.features``, ``Batch.appearance``): node 0 is the ego's global video feature, nodes
  1..N the tracks' pooled features.
- **A temporal encoder per object**: one LSTM, shared by all objects and the ego, runs over
  each object's frames.
- **One ego-centric attention hop**, no graph: after the LSTM, every node's last state h_j is
  embedded (``e_j = E h_j``, no bias), scored by ``w . [e_0 ; e_j] + b`` and the scores
  are softmax-normalised over the nodes present at the last frame, the ego included. The fused
  state is ``[h_0 ; sum_j alpha_j h_j]``: the ego's own state beside the attention-weighted
  sum. (The ego half of the score adds the same number to every node's score, so the weights
  depend on each node's own state; this is the published formula, kept as it is.)
- **A Stop/Go classifier** on the fused state: an MLP of widths 2H, 100, 50, 10, 2 with ReLU,
  dropout 0.1 on the LSTM input and before the classifier, hidden size H = 512.
- **Trained on Stop/Go only** (the reference uses cross-entropy with class weights, Adam at
  lr 5e-4 and weight decay 5e-4; here ``TrainConfig`` sets them, as for every method).
- **Identification by intervention**: when P(Stop) >= delta, each object is removed in turn and
  the one whose removal makes Go most likely is the risk object (the same two-stage rule as
  RAIST, ``raist.risk.intervention.identify_by_removal``), one object at a time (no groups).

Where this implementation had to choose:

- **Features.** The reference crops a 20-channel map of an InceptionResNet-v2 with partial
  convolutions (20 x 8 x 8 = 1280 values per box) and feeds it to the LSTM as it is; here the
  LSTM reads the ``input_dim`` channels of the shared features without a projection.
- **Removal.** The reference removes an object by blanking its box in the image and
  recomputing the frame with partial convolutions, so the ego's global feature changes too.
  Here removal masks the object's node, as for RAIST, and the ego's feature stays the same:
  the clip rebuilt without the track (``Clip.without_tracks``) gives the same output.
- **Absent frames.** The reference feeds an empty crop where an object is missing. Here a node
  absent at frame t keeps its LSTM state and memory from the frame before (zero before its
  first frame), so a node's state depends only on the frames where it is present, and a
  removed node has no effect on any other node.
- **Which nodes are attended.** As in the reference, the nodes present at the last frame
  (the key frame of a clip) and the ego; the others get weight 0 (a score of -inf).
- **The ego state** is the LSTM state of node 0, from the global feature, as in the reference.
- **Frames.** The LSTM runs over all T frames of a clip (the reference: 3 frames, 10 video
  frames apart).
- Positions, vulnerability, the static-scene context and the classes are not read: the model
  has no positional or vulnerability edges.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from raist.config import RiskConfig
from raist.data.batch import Batch
from raist.data.clip import Clip
from raist.methods.spec import MethodSpec, NetworkSpec, StopGoOutput, check_network_inputs
from raist.risk.predictions import RiskPrediction

#: Hidden widths of the Stop/Go classifier after the fused state (the reference's MLP).
CLASSIFIER_WIDTHS: tuple[int, ...] = (100, 50, 10)


@dataclass(frozen=True)
class Li2020Config:
    """Li et al. 2020's network; defaults are the reference's values."""

    input_dim: int = 256  # size of the per-node features a_i^t (set from the clips' features)
    hidden_dim: int = 512  # H: LSTM state and attention embedding size (reference: 512)
    dropout: float = 0.1  # on the LSTM input and before the classifier (reference: 0.1)


class Li2020(nn.Module):
    """Per-node LSTM, one ego-centric attention hop, Stop/Go classifier (module docstring).

    Args:
        config: sizes (defaults = the reference's).
    """

    def __init__(self, config: Li2020Config = Li2020Config()) -> None:  # noqa: B008
        super().__init__()
        self.config = config
        H = config.hidden_dim
        self.cell = nn.LSTMCell(config.input_dim, H)
        self.embed = nn.Linear(H, H, bias=False)  # E
        self.score = nn.Linear(2 * H, 1)  # w, b
        self.dropout = nn.Dropout(config.dropout)
        widths = (2 * H, *CLASSIFIER_WIDTHS)
        layers: list[nn.Module] = []
        for a, b in zip(widths[:-1], widths[1:], strict=True):
            layers += [nn.Linear(a, b), nn.ReLU()]
        self.classifier = nn.Sequential(*layers, nn.Linear(widths[-1], 2))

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
        """Stop/Go logits and the attention of the ego at the last frame.

        ``position``, ``vulnerable``, ``context``, ``category`` and ``ego_pose`` are accepted
        for the common calling convention (``raist.methods.spec.StopGoNetwork``) and not read.

        Shape:
            appearance (B, D_in, T, V), mask (B, T, V) bool -> stop_logits (B, 2), attention
            (B, T, V): the weights alpha_j at the last frame, zero at the other frames.
        """
        check_network_inputs("Li2020", self.config.input_dim, appearance, mask)
        states = self.encode(appearance, mask)  # (B, H, V)
        alpha = self.attend(states, mask[:, -1])  # (B, V)
        fused = torch.cat([states[..., 0], (states * alpha[:, None]).sum(dim=2)], dim=1)  # (B, 2H)
        logits = self.classifier(self.dropout(fused))  # (B, 2)
        attention = torch.zeros_like(mask, dtype=alpha.dtype)  # (B, T, V)
        attention[:, -1] = alpha
        return StopGoOutput(stop_logits=logits, attention=attention)

    def encode(self, appearance: Tensor, mask: Tensor) -> Tensor:
        """Each node's LSTM state after the last frame; absent frames keep the state.

        Shape:
            appearance (B, D_in, T, V), mask (B, T, V) -> (B, H, V).
        """
        B, D, T, V = appearance.shape
        x = torch.where(mask[:, None], appearance, 0.0)  # (B, D, T, V)
        x = x.permute(0, 3, 2, 1).reshape(B * V, T, D)  # (B V, T, D)
        present = mask.permute(0, 2, 1).reshape(B * V, T, 1)  # (B V, T, 1)
        h = x.new_zeros(B * V, self.config.hidden_dim)  # (B V, H)
        c = torch.zeros_like(h)
        for t in range(T):
            h_t, c_t = self.cell(self.dropout(x[:, t]), (h, c))  # (B V, H) each
            h = torch.where(present[:, t], h_t, h)
            c = torch.where(present[:, t], c_t, c)
        return h.view(B, V, -1).permute(0, 2, 1)  # (B, H, V)

    def attend(self, states: Tensor, last: Tensor) -> Tensor:
        """The ego's attention weights over the nodes present at the last frame, ego included.

        Shape:
            states (B, H, V), last (B, V) bool -> (B, V), rows summing to 1.
        """
        e = self.embed(states.transpose(1, 2))  # (B, V, H)
        pair = torch.cat([e[:, :1].expand_as(e), e], dim=2)  # (B, V, 2H): [e_0 ; e_j]
        scores = self.score(pair).squeeze(2)  # (B, V)
        attended = last.clone()
        attended[:, 0] = True  # the ego is always present
        return torch.softmax(scores.masked_fill(~attended, float("-inf")), dim=1)  # (B, V)


def identify(model: Li2020, clips: Sequence[Clip], *, config: RiskConfig,
             seed: int = 0) -> list[RiskPrediction]:
    """The two-stage rule by single removals, ``method`` = "li2020" (``seed`` is unused)."""
    from raist.risk.intervention import identify_by_removal

    return identify_by_removal(model, clips, method="li2020", delta=config.delta,
                               batch_size=config.batch_size)


SPEC = MethodSpec(
    summary="Li et al. 2020: per-node LSTM, one ego-centric attention hop, Stop/Go; removals",
    trained_on="per-node appearance (Clip.features); Stop/Go labels",
    identify=identify,
    network=NetworkSpec(config=Li2020Config, build=Li2020, tasks=("stop",)),
    removal_scores=True,
)
