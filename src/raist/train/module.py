"""Lightning wrapping of the plain network, and the data module over in-memory clips."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.nn import functional as F
from torch.utils.data import DataLoader, Dataset

from raist.config import ModelConfig, TrainConfig
from raist.data.batch import Batch, collate
from raist.data.clip import Clip
from raist.data.vocab import CAUSE_CLASSES, GOALS, STIMULI


def class_weights(clips: Sequence[Clip], model_config: ModelConfig) -> dict[str, list[float]]:
    """Inverse-frequency class weights per task, normalised to mean 1 over present classes.

    Classes absent from ``clips`` get weight 1 (they never appear in the loss anyway).
    """
    batch_labels = collate_labels(clips)
    sizes = {"stop": 2, "goal": model_config.num_goals, "cause": model_config.num_causes}
    out: dict[str, list[float]] = {}
    for task, target in batch_labels.items():
        counts = np.bincount(target, minlength=sizes[task]).astype(np.float64)
        weights = np.ones(sizes[task])
        seen = counts > 0
        weights[seen] = counts[seen].sum() / (seen.sum() * counts[seen])
        out[task] = weights.tolist()
    return out


def collate_labels(clips: Sequence[Clip]) -> dict[str, np.ndarray]:
    """Stop, goal and cause targets of labelled clips, as int arrays [B]."""
    stop, goal, cause = [], [], []
    for clip in clips:
        if clip.labels is None:
            raise ValueError(f"clip {clip.clip_id!r} has no labels; training needs labelled clips")
        stop.append(int(clip.labels.is_stop))
        goal.append(GOALS.index(clip.labels.goal))
        cause.append(CAUSE_CLASSES.index(clip.labels.cause) if clip.labels.cause else 0)
    return {"stop": np.array(stop), "goal": np.array(goal), "cause": np.array(cause)}


def counterfactual_clips(clips: Sequence[Clip], seed: int = 0) -> list[Clip]:
    """Interventions whose outcome the simulator verified, as extra labelled training clips.

    For every Stop clip with causal risk labels (``risk_ids`` / ``risk_groups``, found by
    re-simulating the world without each agent): the clip without each risk object, and
    without each risk group, is a Go clip (the counterfactual branch let the ego go); the clip
    without one other agent, drawn with ``seed``, is still a Stop clip (no single removal of a
    non-risk agent freed the ego). Only use this on data whose risk labels are counterfactual.

    Returns:
        The new clips (ids ``<clip>~without-<ids>``), not including the originals.
    """
    rng = np.random.default_rng(seed)
    go = STIMULI.index("go")
    out: list[Clip] = []
    for clip in clips:
        lab = clip.labels
        if lab is None or not lab.is_stop or not (lab.risk_ids or lab.risk_groups):
            continue
        removals = [(r,) for r in lab.risk_ids] + [tuple(g) for g in lab.risk_groups]
        for ids in removals:
            stimulus = lab.stimulus.copy()
            stimulus[lab.key_frame:] = go
            freed = clip.without_tracks(ids)
            freed.labels = dataclasses.replace(lab, stimulus=stimulus, cause=None, risk_ids=(),
                                               risk_groups=())
            freed.clip_id = f"{clip.clip_id}~without-{'-'.join(map(str, ids))}"
            out.append(freed)
        causal = {i for ids in removals for i in ids}
        others = [int(i) for i in clip.tracks.track_ids if int(i) not in causal]
        if others:
            other = int(rng.choice(others))
            still = clip.without_tracks([other])
            still.clip_id = f"{clip.clip_id}~without-{other}"
            out.append(still)
    return out


class ClipDataset(Dataset[Clip]):
    """Clips with features, in memory."""

    def __init__(self, clips: Sequence[Clip]) -> None:
        self.clips = list(clips)

    def __len__(self) -> int:
        return len(self.clips)

    def __getitem__(self, index: int) -> Clip:
        return self.clips[index]


class ClipDataModule(L.LightningDataModule):
    """Train and validation loaders that collate clips into padded batches."""

    def __init__(self, train: Sequence[Clip], val: Sequence[Clip], config: TrainConfig) -> None:
        super().__init__()
        self.train_set = ClipDataset(train)
        self.val_set = ClipDataset(val)
        self.config = config

    def train_dataloader(self) -> DataLoader[Clip]:
        """Shuffled, seeded."""
        gen = torch.Generator().manual_seed(self.config.seed)
        return DataLoader(self.train_set, batch_size=self.config.batch_size, shuffle=True,
                          collate_fn=collate, num_workers=self.config.num_workers, generator=gen)

    def val_dataloader(self) -> DataLoader[Clip]:
        """In order."""
        return DataLoader(self.val_set, batch_size=self.config.batch_size, shuffle=False,
                          collate_fn=collate, num_workers=self.config.num_workers)


class RaistModule(L.LightningModule):
    """Trains ``raist.model.RAIST`` on the Stop/Go, tactical-behaviour and cause tasks.

    Hyper-parameters are plain dicts so that checkpoints load with ``weights_only=True``.
    """

    def __init__(
        self,
        model_config: dict[str, Any],
        train_config: dict[str, Any],
        class_weights: dict[str, list[float]] | None = None,
        record: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        from raist.model import RAIST

        self.save_hyperparameters()
        self.model_config = ModelConfig(**model_config)
        self.train_config = TrainConfig(**train_config)
        self.model = RAIST(self.model_config)
        weights = class_weights or {}
        for task in ("stop", "goal", "cause"):
            w = weights.get(task) if self.train_config.class_weighting else None
            self.register_buffer(f"{task}_class_weight",
                                 None if w is None else torch.tensor(w, dtype=torch.float32))

    def forward(self, batch: Batch) -> Any:
        """The plain network's output."""
        return self.model(batch)

    def _weight(self, task: str) -> Tensor | None:
        weight = getattr(self, f"{task}_class_weight")
        return weight if isinstance(weight, Tensor) else None

    def losses(self, batch: Batch) -> dict[str, Tensor]:
        """Cross-entropy per task and their weighted sum (``"loss"``)."""
        if batch.stop is None or batch.goal is None or batch.cause is None:
            raise ValueError("training batches need labels; got clips without labels")
        out = self.model(batch)
        cfg = self.train_config
        stop = F.cross_entropy(out.stop_logits, batch.stop, weight=self._weight("stop"))
        goal = F.cross_entropy(out.goal_logits, batch.goal, weight=self._weight("goal"))
        cause = F.cross_entropy(out.cause_logits, batch.cause, weight=self._weight("cause"))
        total = cfg.stop_weight * stop + cfg.goal_weight * goal + cfg.cause_weight * cause
        acc = (out.stop_logits.argmax(-1) == batch.stop).float().mean()
        return {"loss": total, "stop_loss": stop, "goal_loss": goal, "cause_loss": cause,
                "stop_acc": acc}

    def training_step(self, batch: Batch, batch_idx: int) -> Tensor:
        """One optimisation step; logs ``train/*`` per epoch."""
        losses = self.losses(batch)
        self.log_dict({f"train/{k}": v for k, v in losses.items()}, on_step=False,
                      on_epoch=True, batch_size=batch.size, sync_dist=True)
        return losses["loss"]

    def validation_step(self, batch: Batch, batch_idx: int) -> None:
        """Logs ``val/*`` per epoch; ``val/loss`` picks the best checkpoint."""
        losses = self.losses(batch)
        self.log_dict({f"val/{k}": v for k, v in losses.items()}, on_step=False,
                      on_epoch=True, batch_size=batch.size, sync_dist=True,
                      prog_bar=True)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        """Adam with the paper's learning rate."""
        return torch.optim.Adam(self.model.parameters(), lr=self.train_config.learning_rate,
                                weight_decay=self.train_config.weight_decay)


def module_from_configs(
    model_config: ModelConfig,
    train_config: TrainConfig,
    weights: dict[str, list[float]] | None,
    record: dict[str, Any],
) -> RaistModule:
    """Build the Lightning module from config dataclasses."""
    return RaistModule(dataclasses.asdict(model_config), dataclasses.asdict(train_config),
                       weights, record)
