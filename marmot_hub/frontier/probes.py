"""Closed-loop probes: seeded laps of one model under one condition, stopped once the verdict is clear,
and RUN/calibration.json, where every probe and every frontier found is kept.

A probe drives up to `laps` seeded laps and stops as soon as the remaining laps cannot change
which side of the two levels (OOB rate >= 0.8, <= 0.2) or of the kill test it falls on, so a
condition that never makes the model fail costs a few laps and one that always does costs short
ones (a drive ends a few frames after its OOB). Every probe is written to calibration.json as it
finishes; a search that is run again reads its probes back instead of driving them, so an
interrupted stage resumes and a finished one gives the same file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from marmot_hub.errors import MarmotError
from marmot_hub.files import write_json_atomic
from marmot_hub.frontier.search import MISBEHAVING_RATE, NON_MISBEHAVING_RATE, killed

CALIBRATION = "calibration.json"


def probe_seed(seed: int, key: str, lap: int) -> int:
    """The same seeds at every intensity of one search (common random numbers across the curve)."""
    return int(np.random.SeedSequence([seed, *key.encode(), lap]).generate_state(1)[0])


def rate_class(oob: int, laps: int) -> str:
    rate = oob / laps
    return "misbehaving" if rate >= MISBEHAVING_RATE else "non_misbehaving" if rate <= NON_MISBEHAVING_RATE else "between"


def sample_laps(outcomes: Iterator[int | None], laps: int, decided: Callable[[int, int], bool] | None = None) -> list[int | None]:
    """OOB frames (None: stayed on the road) of up to `laps` seeded laps, taken from `outcomes` (an
    executor's results, in lap order) until `decided(oob, driven)` holds; by default once the
    rate's class cannot change whatever the rest give. The laps not needed are not driven (serial)
    or cancelled (Ray)."""
    def settled(oob: int, driven: int) -> bool:
        return rate_class(oob, laps) == rate_class(oob + laps - driven, laps)

    decided = decided or settled
    taken: list[int | None] = []
    for outcome in outcomes:
        taken.append(outcome)
        if len(taken) == laps or decided(sum(o is not None for o in taken), len(taken)):
            break
    if hasattr(outcomes, "close"):
        outcomes.close()
    return taken


def kill_decided(laps: int, original_oob: int, original_laps: int, alpha: float) -> Callable[[int, int], bool]:
    """Stop a mutant's laps once the kill test's verdict cannot change (see `frontier.search.killed`)."""
    def decided(oob: int, driven: int) -> bool:
        rest = laps - driven
        return killed(oob, laps, original_oob, original_laps, alpha)[0] or not killed(oob + rest, laps, original_oob,
                                                                                       original_laps, alpha)[0]
    return decided


@dataclass
class CalibrationFile:
    """RUN/calibration.json: the frontiers found ("anomalies", "mutants") and every probe behind them."""

    run: Path

    @property
    def path(self) -> Path:
        return Path(self.run) / CALIBRATION

    def read(self) -> dict:
        if not self.path.is_file():
            return {"anomalies": [], "mutants": [], "probes": []}
        try:
            data = json.loads(self.path.read_text())
        except (OSError, ValueError) as exc:
            raise MarmotError(f"{self.path}: unreadable calibration ({exc})") from None
        if not isinstance(data, dict) or not all(isinstance(data.get(k, []), list) for k in ("anomalies", "mutants", "probes")):
            raise MarmotError(f"{self.path}: corrupt calibration (expected lists 'anomalies', 'mutants', 'probes')")
        return {"anomalies": [], "mutants": [], "probes": [], **data}

    def update(self, **sections) -> None:
        data = self.read()
        data.update(sections)
        write_json_atomic(self.path, data)

    def probes(self, search: str) -> dict[float, dict]:
        """The recorded probes of one search, by intensity or parameter."""
        return {p["value"]: p for p in self.read()["probes"] if p["search"] == search}

    def add_probe(self, probe: dict) -> None:
        """Record a probe (replacing, in its place, an earlier one of the same search and value)."""
        data, key = self.read(), (probe["search"], probe["value"])
        keys = [(p["search"], p["value"]) for p in data["probes"]]
        if key in keys:
            data["probes"][keys.index(key)] = probe
        else:
            data["probes"].append(probe)
        write_json_atomic(self.path, data)

    def entries(self, section: str, **fields) -> list[dict]:
        return [e for e in self.read()[section] if all(e.get(k) == v for k, v in fields.items())]


def probe_record(search: str, value: float, outcomes: list[int | None], **extra) -> dict:
    oob = [o for o in outcomes if o is not None]
    return {"search": search, "value": value, "laps": len(outcomes), "oob": len(oob),
            "oob_rate": round(len(oob) / len(outcomes), 4), "oob_frames": oob, **extra}
