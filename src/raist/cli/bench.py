"""``raist benchmark``: every method and ablation, several seeds, the paper's Table I."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from raist.cli.errors import CommandError
from raist.cli.run import epoch_or_none
from raist.io import error_message

if TYPE_CHECKING:
    from raist.bench import BenchmarkConfig


def add_benchmark(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Declare ``raist benchmark``."""
    from raist.bench.config import ABLATIONS, QUICK, BenchmarkConfig
    from raist.features.backbones import BACKBONES, DEFAULT_WEIGHTS
    from raist.features.context import CONTEXT_NETWORKS

    d = BenchmarkConfig()
    p = sub.add_parser(
        "benchmark", help="train and evaluate every method and ablation (Table I, several seeds)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="""\
Simulate the benchmark (or reuse a dataset) and extract its features once; train every
network method of raist.methods and every RAIST ablation for each seed with the same
budget, side by side with one torch thread each; identify the validation and test splits
with every method, choose the thresholds on validation and evaluate test once.

Writes OUT/results.md (the Table I layout: mean ± std over seeds with 95 % bootstrap
intervals, F1, false alarms, training and identification times; paired comparisons
against RAIST), OUT/results.json (the raist evaluate schema, one entry per run, plus the
aggregates) and OUT/macc_<cause>.png. A rerun resumes: a trained network is not trained
again, an interrupted training goes on from its last checkpoint.""",
        epilog="""\
examples:
  raist benchmark --out runs/standard --preset standard --seeds 3
  raist benchmark --out runs/quick --quick
  raist benchmark --out runs/gpu --data data/standard --accelerator gpu --parallel 4
  raist benchmark --out runs/mine --data data/standard --methods range raist li2020 \\
      --ablations no-distance-gate""")
    p.add_argument("--out", required=True, help="output folder (a rerun resumes it)")
    g = p.add_argument_group("data")
    g.add_argument("--data", default=None,
                   help="a dataset to reuse as it is (default: OUT/data, simulated)")
    g.add_argument("--preset", default=None,
                   help="simulate this preset into the dataset folder first, resuming it "
                        "(default: standard, demo with --quick, unless --data is given)")
    g.add_argument("--clips", type=int, default=None,
                   help="simulated clips (default: the preset's; 16 with --quick)")
    g.add_argument("--workers", type=int, default=d.sim_workers,
                   help=f"simulation processes (default: {d.sim_workers})")
    g = p.add_argument_group("what runs")
    g.add_argument("--methods", nargs="*", default=None, metavar="METHOD",
                   help="rows from the registry raist.methods.METHODS (default: all of them; "
                        f"--quick: {' '.join(QUICK['methods'])})")  # type: ignore[arg-type]
    g.add_argument("--ablations", nargs="*", default=None, metavar="ABLATION",
                   choices=list(ABLATIONS),
                   help="RAIST's ablations, one switch each (default: all: "
                        f"{', '.join(ABLATIONS)}; --quick: "
                        f"{' '.join(QUICK['ablations'])}; "  # type: ignore[arg-type]
                        "none: give the flag alone)")
    g.add_argument("--add", action="append", default=[], metavar="NAME=FLAGS",
                   help="another RAIST row: its name and the raist train flags added after "
                        "RAIST's recipe, e.g. --add 'raist-mirror=--mirror 0.5' (repeatable)")
    g.add_argument("--paper-row", action=argparse.BooleanOptionalAction, default=None,
                   help="also train the paper-faithful row raist-paper (the paper's network "
                        "and training, none of RAIST's recipe), with as many seeds as the "
                        "others (default: on; --quick: off)")
    g.add_argument("--ensembles", action=argparse.BooleanOptionalAction, default=d.ensembles,
                   help="also report, after each network row, the ensemble of its seeds' "
                        "networks (row <name>-ens: their mean P(Stop) and removal scores; "
                        "nothing more is trained) and compare RAIST's with every other row "
                        "(default: off)")
    g.add_argument("--ensemble", action="append", default=[], metavar="NAME=ROW,ROW",
                   help="also report an ensemble across rows: row NAME averages the networks "
                        "of every seed of the rows listed (one method, e.g. --ensemble "
                        "'raist-all=raist,raist-lw'; nothing more is trained; repeatable)")
    g.add_argument("--seeds", type=int, default=None,
                   help=f"training seeds 1 .. N of every learned method (default: {d.seeds}; "
                        f"--quick: {QUICK['seeds']})")
    g.add_argument("--report-only", action=argparse.BooleanOptionalAction, default=False,
                   help="train nothing: identify and report the runs whose network is trained "
                        "(e.g. while the others still train elsewhere); the table names those "
                        "left out")
    g.add_argument("--quick", action=argparse.BooleanOptionalAction, default=False,
                   help="tiny version (a minute on a tiny dataset), as the tests run it: "
                        "1 epoch, D = 8, a few methods, one ablation, 2 seeds; flags given "
                        "beside it win")
    g = p.add_argument_group("budget of every network")
    g.add_argument("--train-clips", type=int, default=None, metavar="N",
                   help="train every network on N clips of the training split (raist train "
                        "--train-clips: nested subsets, for a learning curve; default: all)")
    g.add_argument("--epochs", type=int, default=None,
                   help=f"training epochs (default: {d.epochs}; --quick: 1)")
    g.add_argument("--average-from", type=epoch_or_none, default=False,
                   help="best.pt is the mean of the weights after every epoch from this one on; "
                        f"'none' for the best checkpoint (default: {d.average_from})")
    g.add_argument("--batch-size", type=int, default=None,
                   help=f"clips per step (default: {d.batch_size})")
    g.add_argument("--size-pool", type=int, default=None,
                   help=f"batches of clips of about one size (default: {d.size_pool}; 0: "
                        "shuffled)")
    g.add_argument("--hidden-dim", type=int, default=None,
                   help=f"D of every network (default: {d.hidden_dim}; --quick: 8)")
    g.add_argument("--dropout", type=float, default=d.dropout,
                   help=f"before the heads (default: {d.dropout})")
    g.add_argument("--lr", type=float, default=d.learning_rate,
                   help=f"Adam learning rate (default: {d.learning_rate})")
    g.add_argument("--weight-decay", type=float, default=d.weight_decay,
                   help=f"Adam L2 penalty (default: {d.weight_decay})")
    g.add_argument("--monitor", default=d.monitor,
                   choices=["val/loss", "val/stop_loss", "val/macc"],
                   help=f"picks the best checkpoint without averaging (default: {d.monitor})")
    g = p.add_argument_group("features (shared by every network)")
    g.add_argument("--backbone", default=d.backbone, choices=list(BACKBONES),
                   help=f"video backbone, as raist train's (default: {d.backbone})")
    g.add_argument("--backbone-weights", default=d.backbone_weights,
                   help="'none' (a seeded initialisation), 'kinetics', 'imagenet' or a .pth "
                        "path (default: the backbone's own: "
                        + ", ".join(f"{k} {v or 'none'}" for k, v in DEFAULT_WEIGHTS.items())
                        + ")")
    g.add_argument("--feature-seed", type=int, default=d.feature_seed,
                   help=f"seed of a random initialisation (default: {d.feature_seed})")
    g.add_argument("--context", action=argparse.BooleanOptionalAction, default=d.context,
                   help="static-scene context features; the no-context ablation needs them "
                        "(default: off)")
    g.add_argument("--context-backbone", default=d.context_backbone,
                   choices=list(CONTEXT_NETWORKS),
                   help=f"network of the context (default: {d.context_backbone})")
    g.add_argument("--context-weights", default=d.context_weights,
                   help=f"weights of the context network (default: {d.context_weights})")
    g = p.add_argument_group("where it runs")
    g.add_argument("--parallel", type=int, default=d.parallel,
                   help="trainings and identifications at once, one torch thread each "
                        f"(default: {d.parallel}; 1 when each training takes all --devices)")
    g.add_argument("--accelerator", default=d.accelerator,
                   help="Lightning accelerator of every training, e.g. cpu or gpu; "
                        f"identification uses the same device (default: {d.accelerator})")
    g.add_argument("--devices", default=d.devices,
                   help=f"Lightning devices of every training, e.g. 4 (default: {d.devices})")
    g.add_argument("--strategy", default=d.strategy,
                   help=f"Lightning strategy of every training, e.g. ddp (default: {d.strategy})")
    g = p.add_argument_group("evaluation")
    g.add_argument("--groups", action=argparse.BooleanOptionalAction, default=d.groups,
                   help="RAIST also removes candidate risk groups (default: on)")
    g.add_argument("--resamples", type=int, default=None,
                   help=f"bootstrap resamples of the intervals (default: {d.resamples}; "
                        f"--quick: {QUICK['resamples']})")
    g.add_argument("--bootstrap-seed", type=int, default=d.bootstrap_seed,
                   help=f"seed of the resamples (default: {d.bootstrap_seed})")
    g.add_argument("--compare", nargs="+", default=None, metavar="ROW",
                   help="rows compared (paired bootstrap) with every other row, e.g. "
                        "--compare raist raist-mirror (default: "
                        f"{' '.join(d.compare)})")
    g.add_argument("--max-false-alarm", type=_percent_or_none, default=d.max_false_alarm,
                   metavar="PCT",
                   help="the 'delta for F1' rows take the best validation F1 among the "
                        "thresholds with at most PCT %% validation false alarms; 'none': no cap "
                        f"(default: {d.max_false_alarm})")
    p.add_argument("--verbose", action=argparse.BooleanOptionalAction, default=False,
                   help="let Lightning's banners through into the runs' train.log (default: off)")
    p.set_defaults(func=_run_benchmark)


def identify_device(accelerator: str) -> str:
    """The torch device of identification for a Lightning ``accelerator``."""
    import torch

    if accelerator in ("gpu", "cuda") or (accelerator == "auto" and torch.cuda.is_available()):
        return "cuda"
    if accelerator == "mps":
        return "mps"
    return "cpu"


def _run_benchmark(args: argparse.Namespace) -> int:
    import dataclasses
    import shlex

    from raist.bench import QUICK, BenchmarkConfig, BenchmarkError, run_benchmark
    from raist.bench.config import PAPER_VARIANT
    from raist.features.weights import WeightsUnavailableError
    from raist.sim.generate import SimulationError

    fields = {"out": args.out, "data": args.data, "preset": args.preset,
              "sim_workers": args.workers, "dropout": args.dropout,
              "learning_rate": args.lr, "weight_decay": args.weight_decay,
              "monitor": args.monitor, "backbone": args.backbone,
              "backbone_weights": args.backbone_weights, "feature_seed": args.feature_seed,
              "context": args.context, "context_backbone": args.context_backbone,
              "context_weights": args.context_weights, "report_only": args.report_only,
              "parallel": args.parallel, "accelerator": args.accelerator,
              "devices": args.devices, "strategy": args.strategy,
              "identify_device": identify_device(args.accelerator), "groups": args.groups,
              "bootstrap_seed": args.bootstrap_seed, "verbose": args.verbose,
              "max_false_alarm": args.max_false_alarm, "ensembles": args.ensembles,
              "command": shlex.join(getattr(args, "command_line", ["raist", "benchmark"]))}
    cfg = BenchmarkConfig(**{**(QUICK if args.quick else {}), **fields})
    overrides = {k: getattr(args, k) for k in ("clips", "seeds", "epochs", "batch_size",
                                               "size_pool", "hidden_dim", "resamples",
                                               "train_clips")
                 if getattr(args, k) is not None}
    if args.methods is not None:
        overrides["methods"] = tuple(args.methods)
    if args.ablations is not None:
        overrides["ablations"] = tuple(args.ablations)
    if args.paper_row is not None:
        overrides["variants"] = (PAPER_VARIANT,) if args.paper_row else ()
    if args.add:
        overrides["additions"] = tuple(_addition(text) for text in args.add)
    if args.ensemble:
        overrides["joint_ensembles"] = tuple(_joint_ensemble(text) for text in args.ensemble)
    if args.compare is not None:
        overrides["compare"] = tuple(args.compare)
    if args.average_from is not False:
        overrides["average_from"] = args.average_from
    cfg = dataclasses.replace(cfg, **overrides)
    at_least = {"seeds": 1, "epochs": 1, "parallel": 1, "batch_size": 1, "hidden_dim": 1,
                "sim_workers": 1, "clips": 1, "train_clips": 1, "size_pool": 0, "resamples": 0}
    for name, least in at_least.items():
        value = getattr(cfg, name)
        if value is not None and value < least:
            flag = "workers" if name == "sim_workers" else name.replace("_", "-")
            raise CommandError(f"--{flag}: expected a number >= {least}, got {value}")
    if cfg.average_from is not None and not 0 <= cfg.average_from < cfg.epochs:
        raise CommandError(f"--average-from: expected an epoch in [0, {cfg.epochs}) (the "
                           f"epochs), or 'none', got {cfg.average_from}")
    if args.compare is not None or cfg.joint_ensembles:
        _check_compared(cfg)
    try:
        run_benchmark(cfg)
    except (BenchmarkError, SimulationError, WeightsUnavailableError, ValueError, OSError,
            KeyError) as err:
        raise CommandError(error_message(err)) from None
    return 0


def _check_compared(cfg: BenchmarkConfig) -> None:
    """Every row named by ``--compare`` or ``--ensemble`` is a row of the table.

    ``--compare`` may also name an ensemble: a row's (``--ensembles``) or ``--ensemble``'s.
    """
    from raist.bench.config import plan_rows
    from raist.methods import get_method

    try:
        rows, _ = plan_rows(cfg)
    except ValueError as err:
        raise CommandError(str(err)) from None
    names = [r.name for r in rows]
    for name, sources in cfg.joint_ensembles:
        unknown = [n for n in sources if n not in names]
        if unknown:
            raise CommandError(f"--ensemble {name}: no row {', '.join(map(repr, unknown))} in "
                               f"this table; its rows: {' '.join(names)}")
        if name in names or (cfg.ensembles and name in [f"{n}-ens" for n in names]):
            raise CommandError(f"--ensemble {name}: the table already has a row {name!r}; "
                               "name the ensemble otherwise")
        # what ensemble_runs refuses after every training, refused before the first one
        of = [next(r for r in rows if r.name == source) for source in sources]
        if len({r.method for r in of}) > 1 or get_method(of[0].method).network is None:
            raise CommandError(f"--ensemble {name}: its rows must be network rows of one "
                               f"method, got {', '.join(f'{r.name} ({r.method})' for r in of)}")
        members = sum(cfg.seeds if r.seeded else 1 for r in of)
        if members < 2:
            raise CommandError(f"--ensemble {name}: the rows {', '.join(sources)} have "
                               f"{members} network(s) with --seeds {cfg.seeds}; an ensemble "
                               "needs two or more: give --seeds 2 or more, or more rows")
    known = (names + ([f"{n}-ens" for n in names] if cfg.ensembles else [])
             + [name for name, _ in cfg.joint_ensembles])
    unknown = [n for n in cfg.compare if n not in known]
    if unknown:
        raise CommandError(f"--compare: no row {', '.join(map(repr, unknown))} in this table; "
                           f"its rows: {' '.join(names)}")


def _joint_ensemble(text: str) -> tuple[str, tuple[str, ...]]:
    """``--ensemble NAME=ROW,ROW`` -> (name, rows)."""
    name, sep, rest = text.partition("=")
    sources = tuple(s.strip() for s in rest.split(",") if s.strip())
    if not sep or not name.strip() or len(sources) < 1:
        raise CommandError(f"--ensemble: expected NAME=ROW,ROW (e.g. 'raist-all=raist,raist-lw'),"
                           f" got {text!r}")
    return name.strip(), sources


def _addition(text: str) -> tuple[str, tuple[str, ...]]:
    """``--add NAME=FLAGS`` -> (name, flags)."""
    import shlex

    name, sep, flags = text.partition("=")
    if not sep or not name.strip() or not flags.strip():
        raise CommandError(f"--add {text!r}: expected NAME=FLAGS, e.g. "
                           "'raist-mirror=--mirror 0.5'")
    try:
        return name.strip(), tuple(shlex.split(flags))
    except ValueError as err:
        raise CommandError(f"--add {text!r}: its flags cannot be read ({err}); quote them as "
                           "a shell would, e.g. 'raist-mirror=--mirror 0.5'") from None


def _percent_or_none(text: str) -> float | None:
    """``--max-false-alarm``: a percentage in [0, 100], or 'none'."""
    if text.strip().lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a percentage or 'none', got {text!r}") from None
    if not 0.0 <= value <= 100.0:
        raise argparse.ArgumentTypeError(f"expected a percentage in [0, 100], got {value}")
    return value
