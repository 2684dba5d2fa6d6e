"""What a bench case is: its id, kind, parameters and target, and the roofline floor it is held to.

The suite (:mod:`harness.bench.suite`) builds and times the cases; the case kinds of other stages
(:mod:`harness.bench.glossy`, :mod:`harness.scoring.bench`) import these two types from here.
"""

from __future__ import annotations

from dataclasses import dataclass

from .machine import Rates


@dataclass(frozen=True)
class Floor:
    flops: float
    bytes: float
    flop_rate: str  # which measured rate the flops are divided by
    formula: str

    def seconds(self, rates: Rates) -> float:
        return max(self.flops / getattr(rates, self.flop_rate), self.bytes / rates.bandwidth)

    def bound(self, rates: Rates) -> str:
        return "compute" if self.flops / getattr(rates, self.flop_rate) >= self.bytes / rates.bandwidth else "memory"

    def to_json(self, rates: Rates) -> dict:
        return {"flops": self.flops, "bytes": self.bytes, "flop_rate": self.flop_rate,
                "seconds": self.seconds(rates), "bound": self.bound(rates), "formula": self.formula}


@dataclass(frozen=True)
class Case:
    id: str
    kind: str
    params: dict
    target_s: float | None = None
