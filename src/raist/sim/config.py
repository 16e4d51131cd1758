"""``SimConfig``: every setting of a ``raist simulate`` run, filled by the CLI."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

#: Scenario templates, in the order used by the default mix.
SCENARIOS: tuple[str, ...] = (
    "crossing_vehicle",
    "crossing_pedestrian",
    "parked_vehicle",
    "congestion",
    "sign",
    "red_light",
    "go",
)

#: Default proportions of the scenario templates.
DEFAULT_MIX: dict[str, float] = {
    "crossing_vehicle": 2.0,
    "crossing_pedestrian": 2.0,
    "parked_vehicle": 1.0,
    "congestion": 1.0,
    "sign": 1.0,
    "red_light": 1.0,
    "go": 2.0,
}


#: Numeric settings that ``validate`` bounds on their own, by how: a negative range tracks
#: nobody, 0 removal candidates label no risk object, a 0-pixel image cannot be rendered.
_POSITIVE = ("track_range", "cf_range", "cf_horizon")
_AT_LEAST_ONE = ("width", "height", "cf_max_candidates")
_NON_NEGATIVE = ("stop_speed", "go_gain", "background_vehicles", "background_persons")


@dataclass
class SimConfig:
    """Settings of a simulated-dataset run (defaults give the benchmark's standard clips)."""

    out: str = "runs/sim"  # output folder of the dataset
    clips: int = 200  # number of clips in the whole dataset (all shards together)
    seed: int = 0  # master seed: clip i is a pure function of (seed, i)
    mix: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_MIX))  # template weights
    families: tuple[str, ...] = ()  # network families to draw from; () = DEFAULT_FAMILIES
    test_families: tuple[str, ...] = ()  # families held out as the test split
    networks_per_family: int = 16  # distinct seeded networks per family [-]
    test_networks_per_family: int = 0  # networks of each non-test family held out for test [-]
    workers: int = 1  # simulation processes
    shard: tuple[int, int] = (0, 1)  # (i, n): this run makes clips with index % n == i
    render: bool = True  # render RGB / depth / instance frames (else boxes by projection only)
    num_frames: int = 20  # T, frames per clip
    frame_rate: float = 3.0  # ego recording rate [Hz]
    steps_per_frame: int = 1  # SUMO steps per frame (step length = 1 / (rate * this)) [-]
    width: int = 356  # image width [px]
    height: int = 200  # image height [px]
    hfov_deg: float = 90.0  # horizontal field of view [deg]
    track_range: float = 60.0  # agents farther than this from the ego are not tracked [m]
    cf_range: float = 60.0  # agents nearer than this at the fork are removal candidates [m]
    cf_max_candidates: int = 10  # at most this many single removals per clip (nearest) [-]
    stop_speed: float = 2.0  # ego slower than this is "stop" [m/s]
    go_speed: float = 3.0  # a branch "goes" when the ego reaches this speed [m/s]
    go_gain: float = 4.0  # ... and drives this much farther than the unchanged world [m]
    cf_horizon: float = 2.0  # branches run this long past the key frame [s]
    background_vehicles: int = 30  # background vehicles per clip [-]
    background_persons: int = 14  # background pedestrians per clip [-]
    background_near: bool = True  # background origins prefer the template's junction
    max_attempts: int = 6  # scenario attempts per clip before falling back to a Go clip [-]
    queued_lead: float = 0.0  # share of crossing_vehicle clips where a car ahead of the ego
    #   yields to the crossing traffic first and the ego queues behind it (a chain) [-]
    val_fraction: float = 0.15  # share of non-test clips in the validation split [-]

    @property
    def step_length(self) -> float:
        """SUMO step length [s] (a divisor of the frame interval)."""
        return round(1.0 / (self.frame_rate * self.steps_per_frame), 3)

    def validate(self) -> None:
        """Check ranges; raise ValueError naming the field, what came and how to fix it."""
        if self.clips < 1:
            raise ValueError(f"clips must be >= 1, got {self.clips}")
        if not 0.0 <= self.queued_lead <= 1.0:
            raise ValueError(f"queued_lead must be in [0, 1], got {self.queued_lead}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        i, n = self.shard
        if n < 1 or not 0 <= i < n:
            raise ValueError(f"shard must be i/n with 0 <= i < n, got {i}/{n}")
        unknown = sorted(set(self.mix) - set(SCENARIOS))
        if unknown:
            raise ValueError(f"mix: unknown scenario(s) {unknown}; known: {', '.join(SCENARIOS)}")
        if not all(math.isfinite(w) and w >= 0 for w in self.mix.values()) or \
                sum(self.mix.values()) <= 0:
            raise ValueError(f"mix: weights must be finite, >= 0 and not all 0, got {self.mix}")
        from raist.sim.network import FAMILIES

        for name in (*self.families, *self.test_families):
            if name not in FAMILIES:
                raise ValueError(
                    f"family {name!r} is unknown; known families: {', '.join(FAMILIES)}"
                )
        if self.networks_per_family < 1:
            raise ValueError(f"networks_per_family must be >= 1, got {self.networks_per_family}")
        if not 0 <= self.test_networks_per_family < self.networks_per_family:
            raise ValueError(
                f"test_networks_per_family must be in [0, networks_per_family = "
                f"{self.networks_per_family}), got {self.test_networks_per_family}: training "
                "families need networks left for training")
        if self.test_networks_per_family and self.networks_per_family < 3:
            raise ValueError(
                f"test_networks_per_family = {self.test_networks_per_family} needs "
                f"networks_per_family >= 3, got {self.networks_per_family}: with fewer, the "
                "splits are by clip, so the test networks' clips would also be in training; "
                "draw more networks or hold out test families instead")
        if self.num_frames < 2:
            raise ValueError(f"num_frames must be >= 2, got {self.num_frames}")
        if not (math.isfinite(self.frame_rate) and self.frame_rate > 0):
            raise ValueError(f"frame_rate must be a positive number of Hz, got {self.frame_rate}")
        if self.steps_per_frame < 1:
            raise ValueError(f"steps_per_frame must be >= 1, got {self.steps_per_frame}")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {self.max_attempts}")
        bounds = [(n, "> 0", lambda v: v > 0) for n in _POSITIVE]
        bounds += [(n, ">= 1", lambda v: v >= 1) for n in _AT_LEAST_ONE]
        bounds += [(n, ">= 0", lambda v: v >= 0) for n in _NON_NEGATIVE]
        for name, words, holds in bounds:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or not holds(value):
                raise ValueError(f"{name} must be a finite number {words}, got {value!r}")
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError(f"hfov_deg must be in (0, 180) degrees, got {self.hfov_deg}")
        if self.go_speed <= self.stop_speed:
            raise ValueError(
                f"go_speed ({self.go_speed} m/s) must exceed stop_speed ({self.stop_speed} m/s): "
                "an ego at one speed would be stopped and going at once")
        if not 0.0 <= self.val_fraction < 1.0:  # (NaN too)
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if not self.test_families and not self.test_networks_per_family \
                and self.val_fraction >= 0.5:
            raise ValueError(
                f"val_fraction must be below 0.5 without test families or test networks (test "
                f"takes as many networks as validation, so {self.val_fraction} leaves no test "
                "or no training networks); lower it or hold out test families")

    @classmethod
    def from_dict(cls, record: dict[str, Any], **overrides: Any) -> SimConfig:
        """The settings recorded by ``to_dict`` (e.g. ``dataset.json``'s ``config``).

        Unknown keys are ignored; missing ones take their defaults.
        """
        known = {f.name for f in dataclasses.fields(cls)}
        fields = {k: v for k, v in {**record, **overrides}.items() if k in known}
        for name in ("families", "test_families", "shard"):
            if name in fields:
                fields[name] = tuple(fields[name])
        return cls(**fields)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able settings (recorded in ``dataset.json``)."""
        d = dataclasses.asdict(self)
        d["families"] = list(self.families)
        d["test_families"] = list(self.test_families)
        d["shard"] = list(self.shard)
        return d


#: Mix of the standard preset: the rarer agent causes (crossing and parked vehicles) weigh more,
#: so that its test split holds at least 200 samples of each cause.
STANDARD_MIX: dict[str, float] = {
    "crossing_vehicle": 3.0,
    "crossing_pedestrian": 2.0,
    "parked_vehicle": 3.0,
    "congestion": 2.0,
    "sign": 1.0,
    "red_light": 1.0,
    "go": 2.0,
}

#: ``raist simulate --preset NAME``: SimConfig fields of each preset (flags given on the
#: command line override them). ``demo`` is the data of ``raist demo``; ``standard`` is the
#: benchmark of record (test = the ``suburb`` family and 3 unseen networks of each other
#: family); ``large`` is the same benchmark five times larger, meant for ``--shard i/n``.
PRESETS: dict[str, dict[str, Any]] = {
    "demo": {"clips": 1000, "seed": 1, "test_families": ("suburb",),
             "networks_per_family": 16, "test_networks_per_family": 0},
    "standard": {"clips": 4800, "seed": 2, "test_families": ("suburb",),
                 "networks_per_family": 16, "test_networks_per_family": 3,
                 "mix": STANDARD_MIX},
    "large": {"clips": 20000, "seed": 3, "test_families": ("suburb",),
              "networks_per_family": 32, "test_networks_per_family": 6,
              "mix": STANDARD_MIX},
}


def preset_config(name: str, **overrides: Any) -> SimConfig:
    """The ``SimConfig`` of preset ``name`` with ``overrides`` (fields) applied.

    Raises:
        ValueError: naming the known presets.
    """
    if name not in PRESETS:
        raise ValueError(f"preset {name!r} is unknown; known presets: {', '.join(PRESETS)}")
    fields = {**PRESETS[name], **overrides}
    if "mix" in fields:
        fields["mix"] = dict(fields["mix"])
    return SimConfig(**fields)


def parse_mix(text: str) -> dict[str, float]:
    """Parse ``name=weight,name=weight`` into a mix dict.

    Raises:
        ValueError: naming the bad item and the expected form.
    """
    mix: dict[str, float] = {}
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"mix item {item!r} must look like name=weight, e.g. go=2")
        try:
            weight = float(value)
        except ValueError:
            raise ValueError(f"mix item {item!r}: weight {value!r} is not a number") from None
        mix[name.strip()] = weight
    if not mix:
        raise ValueError(f"mix {text!r} is empty; expected e.g. crossing_vehicle=2,go=1")
    return mix
