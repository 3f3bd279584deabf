"""The run's settings, their defaults per device and the parsing of ``--sizes`` (no heavy imports: ``--help``
shows the defaults)."""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, replace
from pathlib import Path

RESULTS_DIR = Path(__file__).resolve().parent / "results"


@dataclass(frozen=True)
class Config:
    """What a run measures: ``repeats`` samples per case and size (fewer where they would exceed
    ``budget_s``) in ``rounds`` round-robin passes, each at least ``min_sample_s``; ``"slow"``-tier cases
    run up to ``slow_max_n`` and at ``reference_n``, where the targets are stated; ``only``: name globs."""

    device: str = "cpu"
    # one size a decade up to the reference 4e6 (float32 working sets from 40 kB to 160 MB: L1 to
    # DRAM) keeps the default run to a few minutes on two cores; add 1e7 with --sizes
    sizes: tuple[int, ...] = (1_000, 10_000, 100_000, 1_000_000, 4_000_000)
    latency_sizes: tuple[int, ...] = (64, 1024)
    dtypes: tuple[str, ...] = ("float32", "float64")
    repeats: int = 6
    rounds: int = 3
    min_sample_s: float = 0.005
    budget_s: float = 1.0
    slow_max_n: int = 1_000_000
    reference_n: int = 4_000_000
    accuracy_n: int = 100_000
    drift_steps: int = 1_000_000
    drift_chains: int = 16
    quick: bool = False
    only: tuple[str, ...] | None = None
    out: Path = RESULTS_DIR

    def to_dict(self) -> dict:
        """The JSON's ``config`` (tuples become lists when written), with whether this is the device's full
        default run, what a committed report must come from."""
        is_default = self == replace(defaults(self.device), out=self.out)
        only = list(self.only) if self.only else None  # no patterns: null, as for a run without --only
        return asdict(self) | {"out": str(self.out), "only": only, "is_default": is_default}


def defaults(device: str = "cpu", quick: bool = False) -> Config:
    """The default configuration of a device; ``quick`` is the seconds-long smoke run."""
    if device not in ("cpu", "cuda"):
        raise ValueError(f"Expected `device` to be 'cpu' or 'cuda', got {device!r}.")
    base = Config()
    if device == "cuda":
        # N up to 1e8, targets at 3.2e7; many short samples (events are precise); slow peers up to
        # 1e7 so a 1e8 float64 run with every peer's temporaries stays well inside 80 GB
        sizes = (10_000, 100_000, 1_000_000, 4_000_000, 10_000_000, 32_000_000, 100_000_000)
        cuda = {"reference_n": 32_000_000, "repeats": 25, "min_sample_s": 0.002, "budget_s": 1.5, "slow_max_n": 10**7}
        base = Config("cuda", sizes, **cuda)
    if quick:
        base = replace(base, sizes=(1_000, 10_000), latency_sizes=(64,), repeats=3, rounds=1, min_sample_s=0.0005,
                       budget_s=0.1, slow_max_n=10_000, accuracy_n=1_000, drift_steps=1_000, drift_chains=2,
                       quick=True, out=RESULTS_DIR / "quick")  # fmt: skip
    return base


def parse_sizes(text: str) -> tuple[int, ...]:
    """``"1e3,1e4,4e6"`` -> ``(1000, 10000, 4000000)``: positive integers, sorted, unique; ValueError else."""
    if not (parts := [p.strip() for p in text.replace("_", "").split(",") if p.strip()]):
        raise ValueError(f"Expected `--sizes` to list sizes like 1e3,1e4, got {text!r}.")
    for p in parts:
        if not re.fullmatch(r"\d+(?:\.\d*)?(?:[eE]\d+)?", p):
            raise ValueError(f"Expected `--sizes` entries to be numbers like 1e3 or 4000000, got {p!r}.")
        if float(p) != int(float(p)) or float(p) < 1:
            raise ValueError(f"Expected `--sizes` entries to be positive integers, got {p!r}.")
    return tuple(sorted({int(float(p)) for p in parts}))


def sizes_for(config: Config, tier: str) -> tuple[int, ...]:
    """The sweep sizes a case of ``tier`` is measured at."""
    if tier in ("slow", "upto"):  # "upto": not even at the reference size
        return tuple(n for n in config.sizes if n <= config.slow_max_n or (tier == "slow" and n == config.reference_n))
    if tier.startswith("ops"):  # the frame, pose and interpolation rows: at the reference size (their out=
        # targets) and at 1e6, where they meet their peers (SciPy's and roma's calls take seconds at 4e6)
        at = (1_000_000,) if tier == "ops-peer" else (config.reference_n, 1_000_000)
        return tuple(n for n in config.sizes if n in at) or config.sizes[-1:]
    return config.sizes
