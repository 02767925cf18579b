"""The statistics of the frontier search.

A mutant configuration is *killed* (DeepCrime, Humbatova et al. 2021) when its closed-loop OOB
rate is significantly higher than the original model's: a one-sided Fisher exact test on the 2x2
table (OOB laps, clean laps) x (mutant, original) at alpha 0.05. DeepCrime searches each
operator's parameter by bisection for the weakest killable value; `Bisection` does that on any
monotone predicate (killed, or an anomaly's OOB rate above a level), remembering every probe so
that a search never pays twice for the same point.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import comb, sqrt
from typing import Callable

ALPHA = 0.05
MISBEHAVING_RATE = 0.8  # an intensity whose OOB rate is at least this fills the misbehaving set
NON_MISBEHAVING_RATE = 0.2  # ... at most this, the non-misbehaving set


def one_sided_fisher(oob_mutant: int, laps_mutant: int, oob_original: int, laps_original: int) -> float:
    """P(at least `oob_mutant` of the OOB laps fall to the mutant) when both models had the same
    OOB probability: the hypergeometric upper tail of Fisher's exact test."""
    for k, n in ((oob_mutant, laps_mutant), (oob_original, laps_original)):
        if not 0 <= k <= n:
            raise ValueError(f"one_sided_fisher: {k} OOB laps out of {n}")
    total, oob = laps_mutant + laps_original, oob_mutant + oob_original
    tail = sum(comb(oob, k) * comb(total - oob, laps_mutant - k) for k in range(oob_mutant, min(oob, laps_mutant) + 1))
    return tail / comb(total, laps_mutant)


def killed(oob_mutant: int, laps_mutant: int, oob_original: int, laps_original: int, alpha: float = ALPHA) -> tuple[bool, float]:
    """(killed, p-value): the mutant leaves the road significantly more often than the original."""
    p = one_sided_fisher(oob_mutant, laps_mutant, oob_original, laps_original)
    return p < alpha, p


@dataclass
class Bisection:
    """The weakest parameter where a monotone predicate holds, between `weak` (expected not to
    hold) and `strong` (the cap). `log`: bisect on a log scale (learning rates); `integer`: on
    whole numbers (epochs), stopping when the two ends are neighbours. The weak end is probed
    last, and only where every probe above it held. Probes are memoised in `probes`, in the order
    they were made."""

    predicate: Callable[[float], bool]
    weak: float
    strong: float
    steps: int = 4
    log: bool = False
    integer: bool = False
    probes: dict[float, bool] = field(default_factory=dict)

    def probe(self, value: float) -> bool:
        if value not in self.probes:
            self.probes[value] = bool(self.predicate(value))
        return self.probes[value]

    def _mid(self, a: float, b: float) -> float:
        mid = sqrt(a * b) if self.log else (a + b) / 2
        return float(round(mid)) if self.integer else float(f"{mid:.3g}")  # names that read well: tud-0.52

    def run(self) -> tuple[float | None, float | None]:
        """(weakest value where it holds, strongest value probed where it does not): None where
        it holds nowhere up to the cap, or already at the weak end."""
        if not self.probe(self.strong):
            return None, self.strong
        lo, hi = self.weak, self.strong
        for _ in range(self.steps):
            mid = self._mid(lo, hi)
            if mid in (lo, hi):
                break
            lo, hi = (lo, mid) if self.probe(mid) else (mid, hi)
        if lo == self.weak and self.probe(self.weak):  # the weak end is probed only where no probe above it held
            return self.weak, None
        return hi, lo


def frontier_intensities(rates: dict[float, float]) -> tuple[float | None, float | None]:
    """(misbehaving, non-misbehaving) intensities from measured OOB rates: the weakest intensity
    with rate >= 0.8, and the largest intensity below it with rate <= 0.2 (None where none)."""
    ordered = sorted(rates.items())
    misbehaving = next((x for x, r in ordered if r >= MISBEHAVING_RATE), None)
    below = [x for x, r in ordered if r <= NON_MISBEHAVING_RATE and (misbehaving is None or x < misbehaving)]
    return misbehaving, (below[-1] if below else None)
