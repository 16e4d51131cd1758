"""What ``raist benchmark`` runs: its settings, RAIST's ablations, the rows and runs of the table.

A **row** of the table is a method of ``raist.methods.METHODS``, an ablation of RAIST (RAIST
with one switch of ``raist train`` turned) or a variant of RAIST (its own ``raist train``
flags in place of RAIST's recipe, ``BenchmarkConfig.variants``). A **run** is a row with one
seed: the training seed of a network (seeds 1 .. ``BenchmarkConfig.seeds``), the draw of a
random method; a method whose spec is not ``seeded`` (range, the supervised reference) has one
run for every seed.

Every network is trained by ``raist train`` with the same budget and the same features
(``shared_train_flags``). A network method may add its own training recipe (``RECIPES``):
RAIST's is the network of record of ``raist demo`` (nodes carry their position, motion and
class and their track's kinematic cues, the key-frame readout, the simulator's verified
removals as training clips, late entries: the best on the standard preset's validation split,
docs/results.md), and the removal head, which learns from the simulator's counterfactual
outcomes. The ablation ``no-counterfactual-training`` keeps the recipe but trains on the clips
alone, without the removal head, as Li et al. and the attention selector do; the row
``raist-paper`` (``PAPER_VARIANT``) is RAIST as the paper builds and trains it, without any of
the recipe.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from raist.features.config import FeatureConfig


@dataclass(frozen=True)
class Ablation:
    """One switch of ``raist train`` that turns one component of RAIST off."""

    flags: tuple[str, ...]  # the flags, after RAIST's recipe (argparse: the last one wins)
    title: str  # the row's title in the table


#: RAIST's ablations by row suffix (the row is ``raist-<name>``), as in the paper's Table II.
ABLATIONS: dict[str, Ablation] = {
    "no-temporal-conv": Ablation(("--no-temporal-conv",), "RAIST w/o temporal convolution"),
    "no-context": Ablation(("--no-context",), "RAIST w/o static-scene context"),
    "no-vulnerability-weights": Ablation(("--no-vulnerability-weights",),
                                         "RAIST w/o vulnerability-specific weights"),
    "no-fourier-mapping": Ablation(("--no-fourier-mapping",), "RAIST w/o Fourier mapping"),
    "no-distance-gate": Ablation(("--no-distance-gate",), "RAIST w/o distance gate"),
    "no-ego-feature": Ablation(("--no-ego-feature",), "RAIST w/o the ego's global feature"),
    "no-counterfactual-training": Ablation(("--no-removal-head",
                                            "--no-counterfactual-training"),
                                           "RAIST w/o counterfactual training"),
    "no-removal-head": Ablation(("--no-removal-head",),
                                "RAIST w/o the removal head (masking alone)"),
}

#: ``raist train`` flags of RAIST beyond the shared ones: the network of ``raist demo``
#: (docs/results.md, "Weight averaging and ensembles").
RAIST_RECIPE: tuple[str, ...] = (
    "--distance-threshold", "40", "--position-scale", "0.05", "--position-features",
    "--motion-features", "--category-features", "--readout", "last",
    "--counterfactual-training", "--counterfactual-others", "2", "--late-entry", "0.3",
    "--track-cues", "--removal-head", "--relational-cues", "--agent-interactions")

#: The paper-faithful row reported beside RAIST: its network trained as the paper trains it
#: (Stop/Go, behaviour and cause labels; risk by intervention), none of RAIST's recipe.
PAPER_VARIANT: tuple[str, tuple[str, ...]] = ("raist-paper", ("--no-counterfactual-training",))

#: Each network method's own ``raist train`` flags (a method without a line has none).
RECIPES: dict[str, tuple[str, ...]] = {"raist": RAIST_RECIPE}

#: Flags whose value may change between a run's sessions (where it trains, not what).
PLACEMENT_FLAGS: tuple[str, ...] = ("--accelerator", "--devices", "--strategy")
#: Flags without a value that may change between sessions (what the log shows).
OUTPUT_FLAGS: tuple[str, ...] = ("--verbose", "--no-verbose")


@dataclass(frozen=True)
class BenchmarkConfig:
    """``raist benchmark``: every method and ablation, several seeds, one table."""

    out: str = "runs/benchmark"  # output folder; a rerun resumes it
    data: str | None = None  # dataset folder to reuse (None: OUT/data, simulated)
    preset: str | None = None  # simulate this preset of raist.sim into the dataset folder
    # first, resuming it (None: ``default_preset`` when ``data`` is None, else reuse ``data``)
    default_preset: str = "standard"  # the preset simulated when neither is given
    clips: int | None = None  # simulated clips (None: the preset's)
    sim_workers: int = 2  # simulation processes
    seeds: int = 3  # training seeds 1 .. seeds of every learned method
    methods: tuple[str, ...] | None = None  # rows from raist.methods.METHODS (None: all)
    ablations: tuple[str, ...] = tuple(ABLATIONS)  # RAIST's ablations (keys of ABLATIONS)
    # more RAIST rows: (name, raist train flags in place of RAIST's recipe); by default the
    # paper-faithful row
    variants: tuple[tuple[str, tuple[str, ...]], ...] = (PAPER_VARIANT,)
    # more RAIST rows: (name, raist train flags after RAIST's recipe), e.g. an augmentation
    additions: tuple[tuple[str, tuple[str, ...]], ...] = ()
    compare: tuple[str, ...] = ("raist",)  # rows compared (paired bootstrap) with every other
    ensembles: bool = False  # add, after each network row, the ensemble of its seeds' networks
    # (one run, "<row>-ens"; compared with every other row where its row is)
    # ensembles across rows: (name, rows), the networks of every seed of those rows averaged
    # as one run "name" (compared with every other row where it is in ``compare``)
    joint_ensembles: tuple[tuple[str, tuple[str, ...]], ...] = ()
    train_clips: int | None = None  # networks train on the first N clips of one fixed random
    # order of the training split (raist train --train-clips; a point of a learning curve); a
    # method fitted here (supervised-tracks) uses the whole split
    # training epochs of every network: on the standard preset's validation split the loss
    # of RAIST's recipe is lowest at epochs 4-6 of 20 and rises after 8 (3 seeds,
    # docs/results.md), so 8 epochs, with the weights of epochs 3-7 averaged
    epochs: int = 8
    average_from: int | None = 3  # best.pt = the mean of the weights from this epoch on
    batch_size: int = 16  # clips per optimisation step
    size_pool: int = 8  # batches of clips of about one size (0: shuffled batches)
    learning_rate: float = 1e-3  # Adam
    weight_decay: float = 1e-4  # Adam L2 penalty
    hidden_dim: int = 64  # D of every network (paper: 256; smaller for 2 CPU cores)
    dropout: float = 0.3  # before the heads
    monitor: str = "val/stop_loss"  # picks the best checkpoint (without weight averaging)
    backbone: str = "small"  # video backbone of every network's features (frozen)
    backbone_weights: str | None = None  # its weights: "none" (a seeded initialisation),
    # "kinetics", "imagenet" or a .pth path (None: the backbone's own, as raist train)
    feature_seed: int = 1  # seed of a random initialisation (one set of features for all)
    context: bool = False  # static-scene context features (off: the CPU budget)
    context_backbone: str = "resnet18"  # network of the context, with ``context``
    context_weights: str = "imagenet"  # weights of the context network, with ``context``
    parallel: int = 2  # trainings (and identifications) at once, one torch thread each
    accelerator: str = "auto"  # Lightning accelerator of every training
    devices: str = "1"  # Lightning devices of every training, e.g. 4 (with --strategy ddp)
    strategy: str = "auto"  # Lightning strategy of every training
    identify_device: str = "cpu"  # torch device of identification
    groups: bool = True  # RAIST also removes candidate risk groups
    # the operating point of the "delta for F1" rows: the best validation F1 among the
    # thresholds with at most this many validation false alarms [%] (None: no cap)
    max_false_alarm: float | None = 15.0
    resamples: int = 1000  # bootstrap resamples of the 95 % intervals
    bootstrap_seed: int = 0  # seed of those resamples
    verbose: bool = False  # let Lightning's banners through (in the runs' logs)
    report_only: bool = False  # train nothing: identify and report the runs whose network
    # has its best.pt (the others are left out, and the table names them)
    command: str = "raist benchmark"  # the command line, for results.md


#: ``raist benchmark --quick``: a tiny budget, a few methods and one ablation (the tests').
QUICK: dict[str, object] = {
    "default_preset": "demo", "clips": 16, "seeds": 2, "epochs": 1, "average_from": None,
    "batch_size": 4, "size_pool": 0, "hidden_dim": 8, "resamples": 200,
    "methods": ("random", "range", "supervised-tracks", "raist", "li2020"),
    "ablations": ("no-temporal-conv",), "variants": (),
}


@dataclass(frozen=True)
class Row:
    """One row of the table: a method, or RAIST with one ablation."""

    name: str  # "li2020", "raist-no-temporal-conv"; the prefix of its runs' names
    method: str  # its key in raist.methods.METHODS
    title: str  # shown in the table
    flags: tuple[str, ...] = ()  # the ablation's raist train flags, after the recipe
    seeded: bool = True  # one run per seed (False: one run)
    recipe: tuple[str, ...] | None = None  # raist train flags in place of its method's recipe
    # (RECIPES; None: that one)
    ensemble_of: tuple[str, ...] | None = None  # the rows whose seeds' networks this row
    # averages (its predictions are their mean, ``raist.risk.ensemble``; nothing of its own is
    # trained)


@dataclass(frozen=True)
class Run:
    """One row with one seed (None: the single run of an unseeded row)."""

    row: Row
    seed: int | None

    @property
    def name(self) -> str:
        """The method name in its predictions and results: ``raist/s1``, or ``range``."""
        return self.row.name if self.seed is None else f"{self.row.name}/s{self.seed}"

    @property
    def stem(self) -> str:
        """Its file and folder name: ``raist-s1``, or ``range``."""
        return self.row.name if self.seed is None else f"{self.row.name}-s{self.seed}"


def plan_rows(cfg: BenchmarkConfig) -> tuple[list[Row], list[str]]:
    """The rows of ``cfg`` in table order, and notes for the table (what was left out, why).

    Raises:
        ValueError: an unknown method or ablation, naming the known ones; no row at all; a
            variant or addition named as another row.
    """
    from raist.methods import METHODS
    from raist.metrics.evaluate import METHOD_TITLES

    methods = tuple(METHODS) if cfg.methods is None else cfg.methods
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"--methods: unknown method(s) {unknown}; expected names of "
                         f"raist.methods.METHODS: {', '.join(METHODS)}")
    bad = [a for a in cfg.ablations if a not in ABLATIONS]
    if bad:
        raise ValueError(f"--ablations: unknown ablation(s) {bad}; expected some of "
                         f"{', '.join(ABLATIONS)}")
    notes = []
    rows = [Row(m, m, METHOD_TITLES.get(m, m),
                seeded=METHODS[m].network is not None or METHODS[m].seeded)
            for m in dict.fromkeys(methods)]
    for name in dict.fromkeys(cfg.ablations):
        if name == "no-context" and not cfg.context:
            notes.append("The ablation `no-context` is left out: the features of this run have "
                         "no static-scene context (`--context` adds it), so RAIST without it "
                         "is the RAIST row.")
            continue
        rows.append(Row(f"raist-{name}", "raist", ABLATIONS[name].title, ABLATIONS[name].flags))
    taken = {row.name for row in rows}
    for kind, extra in (("variant", cfg.variants), ("addition", cfg.additions)):
        for name, flags in extra:
            if name in taken or name in ("data", "predictions"):
                raise ValueError(f"{kind} {name!r}: the name of another row or of a folder of "
                                 f"the benchmark; give the {kind} its own name")
            taken.add(name)
            title = METHOD_TITLES.get(name, name)
            if kind == "variant":
                rows.append(Row(name, "raist", title, recipe=tuple(flags)))
                notes.append(f"`{name}`: RAIST trained with `{' '.join(flags)}` in place of "
                             "its recipe.")
            else:
                rows.append(Row(name, "raist", title, tuple(flags)))
                notes.append(f"`{name}`: RAIST's recipe and `{' '.join(flags)}`.")
    if not rows:
        raise ValueError("--methods and --ablations leave the table without a row; name some "
                         "methods (e.g. --methods range raist) or leave --methods out for all")
    names = [row.name for row in rows]
    for name in [n for n in names if cfg.ensembles and f"{n}-ens" in names]:
        raise ValueError(f"row {name}-ens: with --ensembles it is also the name of the ensemble "
                         f"of the row {name}'s seeds; give the variant or addition another name")
    if cfg.train_clips is not None:
        notes.append(f"Every network trains on {cfg.train_clips} clips of the training split "
                     "(`raist train --train-clips`); a method fitted here uses all of them.")
    return rows, notes


def plan_runs(rows: list[Row], seeds: int) -> list[Run]:
    """Every run of ``rows``: seeds 1 .. ``seeds`` for seeded rows, one run for the others."""
    if seeds < 1:
        raise ValueError(f"--seeds: expected a number of seeds >= 1, got {seeds}")
    return [Run(row, s) for row in rows
            for s in (range(1, seeds + 1) if row.seeded else (None,))]


def shared_train_flags(cfg: BenchmarkConfig) -> list[str]:
    """``raist train`` flags of every network: features, size, budget, placement."""
    weights = [] if cfg.backbone_weights is None else ["--backbone-weights", cfg.backbone_weights]
    flags = ["--backbone", cfg.backbone, *weights,
             "--context" if cfg.context else "--no-context",
             "--context-backbone", cfg.context_backbone, "--context-weights", cfg.context_weights,
             "--feature-seed", str(cfg.feature_seed), "--hidden-dim", str(cfg.hidden_dim),
             "--dropout", str(cfg.dropout), "--epochs", str(cfg.epochs),
             "--batch-size", str(cfg.batch_size), "--size-pool", str(cfg.size_pool),
             "--lr", str(cfg.learning_rate), "--weight-decay", str(cfg.weight_decay),
             "--monitor", cfg.monitor,
             "--average-from", "none" if cfg.average_from is None else str(cfg.average_from)]
    if cfg.train_clips is not None:
        flags += ["--train-clips", str(cfg.train_clips)]
    return flags + ["--accelerator", cfg.accelerator, "--devices", cfg.devices,
                    "--strategy", cfg.strategy] + (["--verbose"] if cfg.verbose else [])


def feature_config(cfg: BenchmarkConfig) -> FeatureConfig:
    """The features every network reads: what ``raist train`` builds from the shared flags."""
    from raist.features.backbones import DEFAULT_WEIGHTS
    from raist.features.config import FeatureConfig

    def weights(value: str) -> str | None:
        return None if value.lower() in ("none", "") else value

    backbone = (DEFAULT_WEIGHTS.get(cfg.backbone) if cfg.backbone_weights is None
                else weights(cfg.backbone_weights))
    return FeatureConfig(backbone=cfg.backbone, weights=backbone, context=cfg.context,
                         context_backbone=cfg.context_backbone,
                         context_weights=weights(cfg.context_weights), seed=cfg.feature_seed)


def train_flags(cfg: BenchmarkConfig, run: Run) -> list[str]:
    """The ``raist train`` flags of one run, after ``--data`` and ``--out``."""
    assert run.seed is not None, "every network run has a seed"
    recipe = RECIPES.get(run.row.method, ()) if run.row.recipe is None else run.row.recipe
    return ["--method", run.row.method, "--seed", str(run.seed), *shared_train_flags(cfg),
            *recipe, *run.row.flags]


def what_it_trains(flags: list[str]) -> list[str]:
    """``flags`` without the placement and output flags (what a resumed run may change)."""
    out, skip = [], False
    for flag in flags:
        if skip:
            skip = False
        elif flag in PLACEMENT_FLAGS:
            skip = True
        elif flag not in OUTPUT_FLAGS:
            out.append(flag)
    return out
