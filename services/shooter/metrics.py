"""Statistics the reports use: bootstrap confidence intervals and the plateau."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

N_BOOTSTRAP = 10_000


@dataclass(frozen=True)
class Estimate:
    """A mean over N episodes with its bootstrap 95 % interval."""

    mean: float
    low: float
    high: float
    n: int

    def as_dict(self) -> dict[str, float | int]:
        return {"mean": self.mean, "ci95": [self.low, self.high], "n": self.n}

    def __str__(self) -> str:
        return f"{self.mean:.2f} [{self.low:.2f}, {self.high:.2f}] (N={self.n})"


def bootstrap(values: Sequence[float], seed: int = 0, confidence: float = 0.95) -> Estimate:
    """Percentile bootstrap of the mean (seeded, so a report is reproducible)."""
    data = np.asarray(values, dtype=np.float64)
    if data.size == 0:
        raise ValueError("cannot estimate from zero episodes")
    rng = np.random.default_rng(seed)
    means = data[rng.integers(0, data.size, (N_BOOTSTRAP, data.size))].mean(axis=1)
    alpha = (1 - confidence) / 2
    low, high = np.quantile(means, [alpha, 1 - alpha])
    return Estimate(float(data.mean()), float(low), float(high), int(data.size))


def plateau(means: Sequence[float]) -> float:
    """The paper's plateau: the best of the last three evaluations."""
    if not means:
        raise ValueError("no evaluations")
    return float(max(means[-3:]))
