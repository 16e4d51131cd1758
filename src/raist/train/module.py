"""Lightning wrapping of the plain network, and the data module over in-memory clips."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Any, cast

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.nn import functional as F
from torch.utils.data import DataLoader, Dataset, Sampler

from raist.config import TrainConfig
from raist.data.batch import Batch, collate
from raist.data.clip import Clip
from raist.data.intent import intent_vector
from raist.data.vocab import CAUSE_CLASSES, GOALS, STIMULI
from raist.model.raist import RAIST
from raist.train.guards import check_finite_loss
from raist.train.sampler import PooledBatchSampler

if TYPE_CHECKING:
    from raist.methods.spec import StopGoNetwork


def class_weights(clips: Sequence[Clip], model_config: Any,
                  mirror: float = 0.0) -> dict[str, list[float]]:
    """Inverse-frequency class weights per task: total / (classes present x count of the class).

    Classes absent from ``clips`` get weight 1 (they never appear in the loss anyway).
    ``model_config`` gives the numbers of goals and causes (the vocabularies' sizes for a
    network config without them). ``mirror`` is the probability that a training clip is
    mirrored (``TrainConfig.mirror``), which swaps left and right goals: the goal counts are
    the expected ones of the mirrored epochs.
    """
    batch_labels = collate_labels(clips)
    sizes = {"stop": 2, "goal": getattr(model_config, "num_goals", len(GOALS)),
             "cause": getattr(model_config, "num_causes", len(CAUSE_CLASSES))}
    out: dict[str, list[float]] = {}
    for task, target in batch_labels.items():
        counts = np.bincount(target, minlength=sizes[task]).astype(np.float64)
        if task == "goal" and mirror > 0:
            from raist.train.mirror import MIRRORED_GOALS

            swapped = np.zeros_like(counts)
            for k, goal in enumerate(GOALS[: len(counts)]):
                swapped[GOALS.index(MIRRORED_GOALS.get(goal, goal))] += counts[k]
            counts = (1.0 - mirror) * counts + mirror * swapped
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


def _causal_removals(clip: Clip) -> list[tuple[int, ...]]:
    """The verified freeing removals of a Stop clip: each risk object, each risk group."""
    lab = clip.labels
    if lab is None or not lab.is_stop or not (lab.risk_ids or lab.risk_groups):
        return []
    return [(r,) for r in lab.risk_ids] + [tuple(g) for g in lab.risk_groups]


def _freed(clip: Clip, ids: tuple[int, ...]) -> Clip:
    """``clip`` without the agents ``ids`` of a freeing removal: a Go clip from the key frame."""
    lab = clip.labels
    assert lab is not None
    stimulus = lab.stimulus.copy()
    stimulus[lab.key_frame:] = STIMULI.index("go")
    freed = clip.without_tracks(ids)
    freed.labels = dataclasses.replace(lab, stimulus=stimulus, cause=None, risk_ids=(),
                                       risk_groups=())
    freed.clip_id = f"{clip.clip_id}~without-{'-'.join(map(str, ids))}"
    return freed


def _still(clip: Clip, other: int, released: Sequence[int] = ()) -> Clip:
    """``clip`` without one non-causal agent (and what it ``released``): still a Stop clip."""
    still = clip.without_tracks([other, *released])
    still.clip_id = f"{clip.clip_id}~without-{'-'.join(map(str, (other, *released)))}"
    return still


def _non_causal(clip: Clip, removals: Sequence[Sequence[int]]) -> list[int]:
    causal = {i for ids in removals for i in ids}
    return [int(i) for i in clip.tracks.track_ids if int(i) not in causal]


def removal_ranking_loss(model: StopGoNetwork, batch: Batch,
                         candidates: int) -> Tensor | None:
    """Listwise loss that ranks a Stop clip's risk object first among its single removals.

    For every Stop clip of ``batch`` with a labelled risk object present, up to ``candidates``
    agents are removed one at a time (by masking the node, which equals removing the track):
    all of its risk objects first, then other agents in random order (torch's global
    generator). With ``z_i`` the Stop-minus-Go logit of the clip without agent i, the loss is
    ``-log(sum_{i in risk} e^{-z_i} / sum_i e^{-z_i})``: the softmax over candidates of how
    much each removal frees the ego, which is what risk identification takes the argmax of.

    Returns:
        The mean over those clips, or None when the batch has none.
    """
    if batch.risk is None or batch.stop is None:
        return None
    valid = batch.node_valid.clone()  # (B, V)
    valid[:, 0] = False  # the ego is never removed
    risk = batch.risk & valid  # (B, V)
    rows = ((batch.stop == 1) & risk.any(dim=1)).nonzero()[:, 0]  # (S,)
    if rows.numel() == 0:
        return None
    prio = torch.rand(rows.numel(), valid.shape[1], device=valid.device)  # (S, V) in [0, 1)
    prio = (prio + 2.0 * risk[rows]).masked_fill(~valid[rows], -1.0)  # risk first, absent last
    top = prio.topk(min(candidates, valid.shape[1] - 1), dim=1)  # (S, k)
    chosen = top.values >= 0  # (S, k): a real candidate
    clip_of = rows[:, None].expand_as(top.indices)[chosen]  # (M,)
    node = top.indices[chosen]  # (M,)
    mask = batch.mask.index_select(0, clip_of).clone()  # (M, T, V)
    mask[torch.arange(node.numel(), device=mask.device), :, node] = False
    out = model.forward_tensors(
        batch.appearance.index_select(0, clip_of), batch.position.index_select(0, clip_of),
        mask, batch.vulnerable.index_select(0, clip_of),
        None if batch.context is None else batch.context.index_select(0, clip_of),
        category=batch.category.index_select(0, clip_of),
        ego_pose=batch.ego_pose.index_select(0, clip_of),
        **({"removal": False,  # only the Stop/Go logits are read
            "intent": None if batch.intent is None else batch.intent.index_select(0, clip_of)}
           if isinstance(model, RAIST) else {}))
    freeing = -(out.stop_logits[:, 1] - out.stop_logits[:, 0])  # (M,) higher = frees more
    lowest = torch.finfo(freeing.dtype).min
    score = freeing.new_full(chosen.shape, lowest).masked_scatter(chosen, freeing)  # (S, k)
    is_risk = torch.zeros_like(chosen).masked_scatter(chosen, risk[clip_of, node])  # (S, k)
    loss = score.logsumexp(dim=1) - score.masked_fill(~is_risk, lowest).logsumexp(dim=1)
    return loss.mean()


def hide_intents(batch: Batch, rate: float) -> Batch:
    """``batch`` with each clip's intent replaced by "unknown" with probability ``rate``.

    Draws from torch's global generator (seeded per epoch in ``RaistModule``).
    """
    if rate <= 0 or batch.intent is None:
        return batch
    hide = torch.rand(batch.size, device=batch.intent.device) < rate  # (B,)
    unknown = torch.from_numpy(intent_vector(None)).to(batch.intent)  # (INTENT_DIM,)
    return dataclasses.replace(
        batch, intent=torch.where(hide[:, None], unknown[None], batch.intent))


def removal_head_loss(removal_logits: Tensor | None, batch: Batch) -> Tensor | None:
    """Binary cross-entropy of the removal head on the agents of the Stop clips of ``batch``.

    The target of an agent is whether removing it let the ego go in the simulator's
    counterfactual branch: true for the clip's risk objects (or the members of its risk groups,
    ``Batch.risk``), false for every other agent, and for every agent of a stop that no agent
    causes (a sign, a red light). Go clips take no part: nothing holds the ego there. The mean
    is over those (clip, agent) pairs.

    Returns:
        The loss, or None without the head, without labels or without a Stop clip with agents.
    """
    if removal_logits is None or batch.risk is None or batch.stop is None:
        return None
    rows = batch.node_valid.clone()  # (B, V)
    rows[:, 0] = False  # the ego is never removed
    rows &= (batch.stop == 1)[:, None]
    if not bool(rows.any()):
        return None
    return F.binary_cross_entropy_with_logits(removal_logits[rows], batch.risk[rows].float())


def removal_head_listwise_loss(removal_logits: Tensor | None, batch: Batch) -> Tensor | None:
    """Softmax cross-entropy of the removal head over the agents of each Stop clip.

    Risk identification names the agent with the highest score, so this loss asks for the
    clip's ranking itself: ``-log(sum_{i in risk} e^{s_i} / sum_i e^{s_i})`` over the agents of
    every Stop clip with a labelled risk object (or risk-group member, ``Batch.risk``) present.
    Unlike ``removal_head_loss``, an agent is scored against the other agents of its clip, so
    the loss is largest where two agents look alike and only one of them holds the ego.

    Returns:
        The mean over those clips, or None without the head, without labels or without such a
        clip.
    """
    if removal_logits is None or batch.risk is None or batch.stop is None:
        return None
    agents = batch.node_valid.clone()  # (B, V)
    agents[:, 0] = False  # the ego is never removed
    risk = batch.risk & agents
    rows = (batch.stop == 1) & risk.any(dim=1)  # (B,)
    if not bool(rows.any()):
        return None
    logits = removal_logits[rows]  # (S, V)
    lowest = torch.finfo(logits.dtype).min
    every = logits.masked_fill(~agents[rows], lowest).logsumexp(dim=1)
    chosen = logits.masked_fill(~risk[rows], lowest).logsumexp(dim=1)
    return (every - chosen).mean()


class CounterfactualDataset(Dataset[Clip]):
    """Training clips plus the simulator's verified interventions, redrawn every epoch.

    Items are, in order: the clips; each clip without each of its risk objects and risk groups
    (Go: the simulator's counterfactual branch let the ego go); then, for every such clip,
    ``others_per_clip`` copies without one non-causal agent (Stop: no single removal of a
    non-risk agent freed the ego), the agent drawn from ``(seed, epoch, item)``. So over the
    epochs the network sees most single removals of the non-causal agents, not one fixed
    removal, while an epoch stays the same length. Only use this on data whose risk labels are
    counterfactual. Call ``set_epoch`` before each epoch
    (``TrainingEpochs`` does it); the draws are reproducible for a given epoch.

    ``others_near`` > 0 draws the non-causal agent with weight ``exp(-d / others_near)``, d
    its distance to the ego [position units] at the key frame (the nearest frame it is
    present): the agents nearest the ego, such as the car queued ahead for the same crossing
    vehicle, are the ones a removal test most easily mistakes for the cause. 0 draws uniformly.

    With ``release``, every removal also drops the queued road users that the simulator's
    branch of that removal let drive on (``raist.risk.release.released_by``, from the branch
    records): the clip without the crossing car then has no car standing ahead for it either,
    as in the re-simulated world whose outcome is the label. Clips without records are
    intervened on as without it.
    """

    def __init__(self, clips: Sequence[Clip], seed: int = 0, others_per_clip: int = 1,
                 others_near: float = 0.0, release: bool = False) -> None:
        from raist.risk.release import released_by
        from raist.risk.track_features import track_features

        self.clips = list(clips)
        self.seed = seed
        self.epoch = 0
        self.freed: list[tuple[int, tuple[int, ...]]] = []  # (clip index, removed ids)
        # (clip index, candidate ids, their draw probabilities or None for uniform)
        self.others: list[tuple[int, list[int], np.ndarray | None]] = []
        # (clip index, removed id) -> what goes with it (with ``release``)
        self.released: dict[tuple[int, int], tuple[int, ...]] = {}
        for index, clip in enumerate(self.clips):
            removals = _causal_removals(clip)
            # the queued car released by the crossing one stays a candidate of its own
            # removal: without it alone the ego still stops
            candidates = _non_causal(clip, removals) if removals else []
            tf = track_features(clip) if release and removals else None
            if release:
                removals = [tuple(dict.fromkeys((*ids, *released_by(clip, ids, tf=tf))))
                            for ids in removals]
            self.freed.extend((index, ids) for ids in removals)
            if candidates:
                probs = _nearness(clip, candidates, others_near) if others_near > 0 else None
                self.others.extend((index, candidates, probs) for _ in range(others_per_clip))
                if release:
                    self.released.update(((index, c), released_by(clip, (c,), tf=tf))
                                         for c in candidates)

    @property
    def num_counterfactual(self) -> int:
        """Intervened clips per epoch."""
        return len(self.freed) + len(self.others)

    def set_epoch(self, epoch: int) -> None:
        """Redraw the non-causal removals for ``epoch``."""
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.clips) + self.num_counterfactual

    def epoch_clips(self) -> list[Clip]:
        """All items of the current epoch, built (e.g. to count labels)."""
        return [self[i] for i in range(len(self))]

    def item_agents(self, item: int) -> int:
        """Agents of item ``item`` (without building it)."""
        n, m = len(self.clips), len(self.freed)
        if item < n:
            return self.clips[item].num_agents
        if item < n + m:
            index, ids = self.freed[item - n]
            return self.clips[index].num_agents - len(set(ids))
        index, other = self._other(item)
        return self.clips[index].num_agents - 1 - len(self.released.get((index, other), ()))

    def _other(self, item: int) -> tuple[int, int]:
        """(clip index, the non-causal agent drawn) of an item of the third part."""
        index, candidates, probs = self.others[item - len(self.clips) - len(self.freed)]
        rng = np.random.default_rng((self.seed, self.epoch, item))
        return index, int(rng.choice(candidates, p=probs))

    def __getitem__(self, item: int) -> Clip:
        n, m = len(self.clips), len(self.freed)
        if item < n:
            return self.clips[item]
        if item < n + m:
            index, ids = self.freed[item - n]
            return _freed(self.clips[index], ids)
        index, other = self._other(item)
        return _still(self.clips[index], other, self.released.get((index, other), ()))


def _nearness(clip: Clip, ids: Sequence[int], scale: float) -> np.ndarray:
    """Draw probabilities ``exp(-d / scale)`` (normalised) of the agents ``ids`` of ``clip``.

    d is the agent's distance to the ego at the key frame, or at its present frame nearest to it.
    """
    tracks = clip.tracks
    distance = np.empty(len(ids))
    for k, tid in enumerate(ids):
        row = tracks.index_of(tid)
        present = np.flatnonzero(tracks.present[row])
        frame = present[np.argmin(np.abs(present - clip.key_frame))]
        distance[k] = float(np.linalg.norm(tracks.position[row, frame]))
    weight = np.exp(-(distance - distance.min()) / scale)  # shifted: no underflow to all zeros
    return weight / weight.sum()


def _hide_frames(clip: Clip, rng: np.random.Generator, prob: float, *, start: bool) -> Clip:
    """``clip`` with the start (``start``) or the end of some tracks hidden.

    Each track of two or more present frames, with probability ``prob``, loses its frames
    before a frame drawn uniformly among its present frames but the first (``start``), or
    after one drawn among them but the last. Returns ``clip`` itself when no track changes.
    """
    present = clip.tracks.present.copy()  # (N, T)
    changed = False
    for n in range(present.shape[0]):
        frames = np.flatnonzero(present[n])
        if len(frames) < 2 or rng.random() >= prob:
            continue
        if start:
            present[n, : frames[rng.integers(1, len(frames))]] = False
        else:
            present[n, frames[rng.integers(0, len(frames) - 1)] + 1:] = False
        changed = True
    if not changed:
        return clip
    return dataclasses.replace(clip, tracks=dataclasses.replace(clip.tracks, present=present))


def late_entries(clip: Clip, rng: np.random.Generator, prob: float) -> Clip:
    """``clip`` with some tracks that start later, as when an agent enters the view late.

    Each track with two or more present frames is, with probability ``prob``, hidden before a
    frame drawn uniformly among its present frames after the first; its last present frame
    always stays. Labels are unchanged: the agents and what they cause are the same, only
    seen for fewer frames. Returns ``clip`` itself when no track changes.
    """
    return _hide_frames(clip, rng, prob, start=True)


def early_exits(clip: Clip, rng: np.random.Generator, prob: float) -> Clip:
    """``clip`` with some tracks that end earlier, as when an agent leaves the view early.

    A crossing car that the camera loses as the ego turns away from it is one. Each track with
    two or more present frames is, with probability ``prob``, hidden after a frame drawn
    uniformly among its present frames before the last; its first present frame always stays.
    Labels are unchanged: the agent is still in the world and causes what it caused, only the
    camera stops seeing it. Returns ``clip`` itself when no track changes.
    """
    return _hide_frames(clip, rng, prob, start=False)


class HiddenFramesDataset(Dataset[Clip]):
    """A training set whose items get ``late_entries`` and ``early_exits``, redrawn every epoch.

    The draws come from ``(seed, epoch, item)``, the late entries' first (so that a set without
    early exits draws what it drew before they existed); ``set_epoch`` is passed on to the
    wrapped set when it has one (a ``CounterfactualDataset``).
    """

    def __init__(self, base: Sequence[Clip] | Dataset[Clip], late_entry: float = 0.0,
                 early_exit: float = 0.0, seed: int = 0) -> None:
        self.base = base
        self.late_entry = late_entry
        self.early_exit = early_exit
        self.seed = seed
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Redraw the hidden frames (and the wrapped set's draws) for ``epoch``."""
        self.epoch = epoch
        if isinstance(self.base, CounterfactualDataset):
            self.base.set_epoch(epoch)

    def __len__(self) -> int:
        return len(self.base)  # type: ignore[arg-type]

    def item_agents(self, item: int) -> int:
        """Agents of item ``item`` (hidden frames never remove a track)."""
        return item_agents(self.base, item)

    def __getitem__(self, item: int) -> Clip:
        clip = self.base[item]
        if self.late_entry > 0:
            clip = late_entries(clip, np.random.default_rng((self.seed, self.epoch, item, 1)),
                                self.late_entry)
        if self.early_exit > 0:
            clip = early_exits(clip, np.random.default_rng((self.seed, self.epoch, item, 2)),
                               self.early_exit)
        return clip


class TrainingEpochs(L.Callback):
    """Tells an epoch-dependent training set which epoch starts, and counts the epochs trained.

    The training set is told through its ``set_epoch``, where it has one, and so is the
    training loader's batch sampler (``PooledBatchSampler``), which Lightning does not tell: it
    only calls ``set_epoch`` on a loader's sampler and on its batch sampler's sampler.
    ``trained`` counts the epochs of this fit only: a resumed fit does not count those before
    it.
    """

    def __init__(self) -> None:
        self.trained = 0

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Count the epoch."""
        self.trained += 1

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Set the epoch of the data module's training set."""
        data = getattr(trainer, "datamodule", None)
        train_set = getattr(data, "train_set", None)
        set_epoch = getattr(train_set, "set_epoch", None)
        if callable(set_epoch):
            set_epoch(trainer.current_epoch)
        batches = getattr(trainer.train_dataloader, "batch_sampler", None)
        set_batches = getattr(batches, "set_epoch", None)
        if callable(set_batches):
            set_batches(trainer.current_epoch)


class ValidationRiskIdentification(L.Callback):
    """After every validation epoch, identify risk objects on the validation clips.

    Logs ``val/macc``: the mean over causes of mAcc with every clip firing (delta = 0), the
    best mAcc any threshold can give, so that a checkpoint can be picked by how well its
    removals name the risk objects rather than by a loss. Identification runs in eval mode
    without gradients on the module's own device.
    """

    def __init__(self, clips: Sequence[Clip]) -> None:
        self.clips = list(clips)

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Log ``val/macc`` (percent)."""
        from raist.config import RiskConfig
        from raist.methods import identify
        from raist.metrics.evaluate import evaluate_predictions
        from raist.risk.threshold import mean_macc

        if trainer.sanity_checking:
            return
        assert isinstance(pl_module, RaistModule)
        preds = identify(pl_module.method, pl_module.model, self.clips,
                         RiskConfig(delta=0.0, groups=False))
        method = next(iter(evaluate_predictions(self.clips, preds,
                                                resamples=0)["methods"].values()))
        value = torch.tensor(mean_macc(method), dtype=torch.float32)
        pl_module.log("val/macc", value, on_epoch=True, sync_dist=True)


def item_agents(dataset: Sequence[Clip] | Dataset[Clip], item: int) -> int:
    """Agents of item ``item`` of a training set, without building it where it can tell."""
    size = getattr(dataset, "item_agents", None)
    return int(size(item)) if callable(size) else dataset[item].num_agents


class ClipDataset(Dataset[Clip]):
    """Clips with features, in memory."""

    def __init__(self, clips: Sequence[Clip]) -> None:
        self.clips = list(clips)

    def __len__(self) -> int:
        return len(self.clips)

    def item_agents(self, item: int) -> int:
        """Agents of clip ``item``."""
        return self.clips[item].num_agents

    def __getitem__(self, index: int) -> Clip:
        return self.clips[index]


class EpochShuffle(Sampler[int]):
    """A permutation of the training set drawn from ``(seed, epoch)``.

    Lightning calls ``set_epoch`` before every epoch, so a run resumed from a checkpoint shuffles
    its later epochs exactly as the uninterrupted run does (a generator seeded once would restart
    from the first epoch's order).
    """

    def __init__(self, size: int, seed: int) -> None:
        self.size, self.seed, self.epoch = size, seed, 0

    def set_epoch(self, epoch: int) -> None:
        """Draw the order of ``epoch``."""
        self.epoch = epoch

    def __len__(self) -> int:
        return self.size

    def __iter__(self) -> Iterator[int]:
        gen = torch.Generator().manual_seed(_epoch_seed(self.seed, self.epoch, 0))
        return iter(torch.randperm(self.size, generator=gen).tolist())


def _epoch_seed(seed: int, epoch: int, stream: int) -> int:
    return int(np.random.SeedSequence((seed, epoch, stream)).generate_state(1)[0])


class ClipDataModule(L.LightningDataModule):
    """Train and validation loaders that collate clips into padded batches."""

    def __init__(
        self, train: Sequence[Clip] | Dataset[Clip], val: Sequence[Clip], config: TrainConfig
    ) -> None:
        super().__init__()
        self.train_set: Dataset[Clip] = (
            train if isinstance(train, Dataset) else ClipDataset(train))
        self.val_set = ClipDataset(val)
        self.config = config

    def train_dataloader(self) -> DataLoader[Clip]:
        """Shuffled by ``EpochShuffle`` (seeded per epoch).

        With ``TrainConfig.size_pool`` > 0 each batch holds clips of about one size
        (``raist.train.sampler.PooledBatchSampler``, also seeded per epoch).
        """
        cfg = self.config
        if cfg.size_pool > 0:
            train_set = self.train_set
            batches = PooledBatchSampler(lambda i: item_agents(train_set, i),
                                         len(train_set),  # type: ignore[arg-type]
                                         cfg.batch_size, cfg.size_pool, seed=cfg.seed)
            return DataLoader(self.train_set, batch_sampler=batches, collate_fn=collate,
                              num_workers=cfg.num_workers)
        sampler = EpochShuffle(len(self.train_set), cfg.seed)  # type: ignore[arg-type]
        # a generator of its own: starting an iterator then never draws from torch's global one
        gen = torch.Generator().manual_seed(cfg.seed)
        return DataLoader(self.train_set, batch_size=cfg.batch_size, sampler=sampler,
                          collate_fn=collate, num_workers=cfg.num_workers, generator=gen)

    def val_dataloader(self) -> DataLoader[Clip]:
        """In order."""
        return DataLoader(self.val_set, batch_size=self.config.batch_size, shuffle=False,
                          collate_fn=collate, num_workers=self.config.num_workers)

    def transfer_batch_to_device(self, batch: Any, device: torch.device,
                                 dataloader_idx: int) -> Any:
        """Move a ``Batch`` with ``Batch.to``.

        Lightning's generic walk over the batch's fields costs more per step than the
        optimiser does on the demo's small network.
        """
        if isinstance(batch, Batch):
            return batch.to(device)
        return super().transfer_batch_to_device(batch, device, dataloader_idx)


class RaistModule(L.LightningModule):
    """Trains the Stop/Go network of a method (``raist.methods``; RAIST by default).

    RAIST learns the Stop/Go, tactical-behaviour and cause tasks; other networks the heads
    their ``NetworkSpec.tasks`` name. Hyper-parameters are plain dicts so that checkpoints
    load with ``weights_only=True``.
    """

    def __init__(
        self,
        model_config: dict[str, Any],
        train_config: dict[str, Any],
        class_weights: dict[str, list[float]] | None = None,
        record: dict[str, Any] | None = None,
        method: str = "raist",
    ) -> None:
        super().__init__()
        from raist.methods import build_network, get_method

        self.save_hyperparameters()
        network = get_method(method).network
        if network is None:
            raise ValueError(f"method {method!r} has no network to train")
        self.method = method
        self.tasks = network.tasks
        self.model_config = network.config(**model_config)
        self.train_config = TrainConfig(**train_config)
        self.model = build_network(method, self.model_config)
        weights = class_weights or {}
        for task in ("stop", "goal", "cause"):
            w = weights.get(task) if self.train_config.class_weighting else None
            self.register_buffer(f"{task}_class_weight",
                                 None if w is None else torch.tensor(w, dtype=torch.float32))

    def forward(self, batch: Batch) -> Any:
        """The plain network's output."""
        return self.model(batch)

    def on_train_epoch_start(self) -> None:
        """Seed torch's global generator (dropout, removal-ranking draws) from (seed, epoch).

        So every epoch is a function of the weights and optimiser state it starts from, and a
        run resumed from a checkpoint repeats the uninterrupted run bit for bit (on one thread).
        """
        torch.manual_seed(_epoch_seed(self.train_config.seed, self.current_epoch, 1))

    def _weight(self, task: str) -> Tensor | None:
        weight = getattr(self, f"{task}_class_weight")
        return weight if isinstance(weight, Tensor) else None

    def losses(self, batch: Batch, *, ranking: bool = False) -> dict[str, Tensor]:
        """Cross-entropy per task and their weighted sum (``"loss"``).

        With ``ranking`` and ``TrainConfig.removal_ranking`` > 0, the weighted
        ``removal_ranking_loss`` is added too (``"ranking_loss"``); with the network's removal
        head, the weighted ``removal_head_loss`` (``"removal_loss"``), and with
        ``TrainConfig.head_listwise`` > 0 the weighted ``removal_head_listwise_loss``
        (``"listwise_loss"``).
        """
        if batch.stop is None or batch.goal is None or batch.cause is None:
            raise ValueError("training batches need labels; got clips without labels")
        out = self.model(batch)
        cfg = self.train_config
        stop = F.cross_entropy(out.stop_logits, batch.stop, weight=self._weight("stop"))
        total = cfg.stop_weight * stop
        losses = {"stop_loss": stop}
        if "goal" in self.tasks:
            goal = F.cross_entropy(out.goal_logits, batch.goal, weight=self._weight("goal"))
            total = total + cfg.goal_weight * goal
            losses["goal_loss"] = goal
        if "cause" in self.tasks:
            cause = F.cross_entropy(out.cause_logits, batch.cause, weight=self._weight("cause"))
            total = total + cfg.cause_weight * cause
            losses["cause_loss"] = cause
        removal = removal_head_loss(getattr(out, "removal_logits", None), batch)
        if removal is not None:
            total = total + cfg.removal_head_weight * removal
            losses["removal_loss"] = removal
        if cfg.head_listwise > 0:
            listwise = removal_head_listwise_loss(getattr(out, "removal_logits", None), batch)
            if listwise is not None:
                total = total + cfg.head_listwise * listwise
                losses["listwise_loss"] = listwise
        acc = (out.stop_logits.argmax(-1) == batch.stop).float().mean()
        losses = {"loss": total, **losses, "stop_acc": acc}
        if ranking and cfg.removal_ranking > 0:
            rank = removal_ranking_loss(cast("StopGoNetwork", self.model), batch,
                                        cfg.ranking_candidates)
            if rank is not None:
                losses["ranking_loss"] = rank
                losses["loss"] = total + cfg.removal_ranking * rank
        return losses

    def training_step(self, batch: Batch, batch_idx: int) -> Tensor:
        """One optimisation step; logs ``train/*`` per epoch.

        Raises:
            NonFiniteLossError: when the loss is NaN or Inf (before its backward pass).
        """
        losses = self.losses(hide_intents(batch, self.train_config.intent_dropout),
                             ranking=True)
        check_finite_loss(losses, epoch=self.current_epoch, step=self.global_step,
                          batch=batch_idx)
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
    model_config: Any,
    train_config: TrainConfig,
    weights: dict[str, list[float]] | None,
    record: dict[str, Any],
) -> RaistModule:
    """Build the Lightning module from config dataclasses.

    ``model_config`` is a network config of ``raist.methods`` (``ModelConfig`` for RAIST);
    its type names the method.
    """
    from raist.methods import method_of_config

    return RaistModule(dataclasses.asdict(model_config), dataclasses.asdict(train_config),
                       weights, record, method=method_of_config(model_config))
