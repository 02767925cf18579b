"""One episode's annotation (SPEC §6), stored in the dataset's meta/marmot_episodes.json.

Every writer (recording, importers) builds this one dataclass; readers get its dict form from
`read_episodes`. Fields a producer does not know stay None and are left out of the file."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class EpisodeAnnotation:
    case_study: str
    group: str  # training, threshold, nominal, external_filter, external_environmental, internal
    circuit: str
    num_frames: int
    driver: str  # model name in RUN/models, `expert`, or who drove a recorded run
    seed: int | None  # None for recordings made outside marmot_hub
    anomaly: str | None = None  # corruption kind, environmental kind or mutant operator
    severity: str | None = None  # corruption severity, environmental setting or mutant parameter
    target: str | None = None  # the set a drive was aimed at (misbehaving / non_misbehaving)
    onset_frame: int | None = None
    oob_frame: int | None = None  # first out-of-bounds frame
    direction: str | None = None
    laps_completed: int | None = None
    scenario: dict | None = None  # the whole simulated scenario, enough to drive it again
    oob_frames: list[int] | None = None  # first frame of every OOB episode (recorded runs)
    recovery_frames: list[int] | None = None
    lap: int | None = None
    source: str | None = None  # the raw recording it was imported from

    @property
    def misbehaved(self) -> bool:
        """Left the road: what decides misbehaving vs non-misbehaving, never the drive's aim."""
        return self.oob_frame is not None

    def to_dict(self) -> dict:
        keep = {"seed", "anomaly", "severity", "onset_frame", "oob_frame"}  # SPEC §7 columns: null, not absent
        return {**{k: v for k, v in asdict(self).items() if v is not None or k in keep}, "misbehaved": self.misbehaved}


def oob_transitions(oob) -> tuple[list[int], list[int]]:
    """From per-frame out-of-bounds flags: the first frame of every OOB episode, and the first
    frame back in bounds after each (ThirdEye's `crashed` column, or the road world's resets)."""
    flags = np.asarray(oob, bool)
    changes = np.flatnonzero(np.diff(flags.astype(int), prepend=0))
    return [int(i) for i in changes if flags[i]], [int(i) for i in changes if not flags[i]]
