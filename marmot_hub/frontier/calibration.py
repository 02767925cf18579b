"""`marmot calibrate`: the intensity of every anomaly kind at the frontier of the original model.

For each evaluation circuit, each corruption and each environmental kind at each placement the
case study's world offers (the lab: the circuit's sharpest curve or its straightest stretch, and
each side of the road where the kind has one; the road: weather holds everywhere), the original
model drives seeded probe laps under the anomaly; a bisection over the intensity (corruption
severity 0 to its cap, an environmental kind over the world's scale for it: 0 to 1 in the lab,
ThirdEye's 10 to 100 % for weather) finds the weakest intensity that makes it leave the road
in >= 80 % of the laps (misbehaving) and the strongest one probed where it does in <= 20 %
(non-misbehaving). A probe is the evaluation drive itself (same start and jitter), cut to
`probe_laps` of a lap with the anomaly from its first frame: about the exposure of a one-lap
evaluation drive, whose corruption starts 20 s in (weather holds from the start), so a
non-misbehaving intensity stays on the road there; a drive aimed at the misbehaving set may go
on until its OOB (`misbehaving_laps`), longer exposed than the probes that found its intensity.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from marmot_hub.errors import MarmotError
from marmot_hub.executor import SERIAL, Executor, Task
from marmot_hub.frontier.probes import CalibrationFile, probe_record, probe_seed, sample_laps
from marmot_hub.frontier.search import MISBEHAVING_RATE, Bisection, frontier_intensities
from marmot_hub.sim.corruptions import PAPER_LEVELS, max_severity
from marmot_hub.sim.drivers import frame_by_frame

PLACEMENTS = ("curve", "straight")
SIDES = ("left", "right")  # of the driving direction; the circuits run counter-clockwise, so right is a curve's outside


@dataclass
class CalibrationConfig:
    """How hard the calibration looks: probe laps per intensity and bisection steps per kind."""

    laps: int = 5  # seeded probe laps per intensity (fewer where the verdict is clear early)
    steps: int = 3  # bisection steps after the two ends
    probe_laps: float = 0.5  # lap fraction a probe drives
    corruptions: list[str] | None = None  # None: every corruption of the case study's world
    environmental: list[str] | None = None  # None: every environmental kind of the world that has an intensity
    placements: list[str] = field(default_factory=lambda: list(PLACEMENTS))
    sides: list[str] = field(default_factory=lambda: list(SIDES))  # searched for kinds with a side

    def kinds(self, world) -> tuple[list[str], list[str]]:
        """(corruptions, environmental kinds) to calibrate in a world."""
        return ([*world.corruption_kinds] if self.corruptions is None else self.corruptions,
                [*world.calibrated_kinds] if self.environmental is None else self.environmental)

    def check(self, where: str, world) -> None:
        corruptions, environmental = self.kinds(world)
        for name, valid, given in (("corruptions", world.corruption_kinds, corruptions),
                                   ("environmental", world.calibrated_kinds, environmental),
                                   ("placements", PLACEMENTS, self.placements), ("sides", SIDES, self.sides)):
            bad = sorted(set(given) - set(valid))
            if bad:
                raise MarmotError(f"{where}: calibration.{name}: unknown {bad}; valid: {', '.join(valid) or 'none'}")
        if self.laps < 1 or not 0 < self.probe_laps <= 1:
            raise MarmotError(f"{where}: calibration: laps must be >= 1 and probe_laps in (0, 1]")


@dataclass(frozen=True)
class AnomalySearch:
    """One kind on one circuit (at one placement): what a probe at an intensity drives."""

    group: str
    kind: str
    circuit: str
    placement: str | None = None
    position: float | None = None
    side: str | None = None
    weak: float = 0.0  # the intensities searched: weak .. strong (a corruption's cap)
    strong: float = 1.0

    @property
    def key(self) -> str:
        return ":".join(str(p) for p in ("anomaly", self.kind, self.circuit, self.placement, self.side) if p is not None)

    def setting(self, intensity: float) -> str:
        """The drive's severity field: a corruption's severity or weather's intensity, or a placed
        kind's intensity:position:side."""
        return f"{intensity:g}" if self.position is None else f"{intensity:g}:{self.position:g}:{self.side or 'left'}"


def anomaly_searches(cfg: CalibrationConfig, circuits: list[str], world) -> list[AnomalySearch]:
    corruptions, environmental = cfg.kinds(world)
    searches = []
    for circuit in circuits:
        searches += [AnomalySearch("external_filter", kind, circuit, strong=max_severity(kind)) for kind in corruptions]
        for kind in environmental:
            weak, strong = world.intensity_range(kind)
            searches += [AnomalySearch("external_environmental", kind, circuit, placement, position, side, weak, strong)
                         for placement, position, side in world.placements(kind, circuit, cfg.placements, cfg.sides)]
    return searches


def calibrate_anomalies(run: Path, evaluation, cfg: CalibrationConfig, case, seed: int = 0,
                        executor: Executor = SERIAL) -> list[dict]:
    """Every anomaly search of the run, written to RUN/calibration.json as it goes; returns the frontiers."""
    from marmot_hub.models import ModelIndex

    file, models = CalibrationFile(run), Path(run) / "models"
    original = ModelIndex(models).driving_model
    found = []
    for search in tqdm(anomaly_searches(cfg, evaluation.circuits, case.world), desc="calibrate", unit="kind"):
        recorded = file.probes(search.key)

        def rate(intensity: float, search=search, recorded=recorded) -> float:
            if intensity not in recorded:
                laps = [Task(f"{search.key}@{intensity:g}/{i}", drive_probe_lap,
                             (case.name, str(models), original, evaluation, cfg.probe_laps, search, intensity,
                              probe_seed(seed, search.key, i)))
                        for i in range(cfg.laps)]
                recorded[intensity] = probe_record(search.key, intensity, sample_laps(executor.map(laps), cfg.laps),
                                                   group=search.group)
                file.add_probe(recorded[intensity])
            return recorded[intensity]["oob_rate"]

        Bisection(lambda x: rate(x) >= MISBEHAVING_RATE, search.weak, search.strong, cfg.steps).run()
        misbehaving, non_misbehaving = frontier_intensities({x: p["oob_rate"] for x, p in recorded.items()})
        for role, intensity in (("misbehaving", misbehaving), ("non_misbehaving", non_misbehaving)):
            if intensity is not None:
                found.append(_frontier_entry(search, role, intensity, recorded[intensity], case.paper_severities(search.kind, role)))
    file.update(anomalies=found)
    return found


def drive_probe_lap(case_name: str, models: str, original: str, evaluation, probe_laps: float, search: AnomalySearch,
                    intensity: float, lap_seed: int) -> int | None:
    """One probe lap of the original model under the search's anomaly at an intensity (a task): its OOB frame."""
    from marmot_hub.case_studies import get_case_study
    from marmot_hub.models import shared_model
    from marmot_hub.record import Drive

    world = get_case_study(case_name).world
    model = shared_model(Path(models) / original)
    drive = Drive(search.group, search.circuit, original, None, search.kind, search.setting(intensity))
    scenario = world.probe_scenario(evaluation, drive, np.random.default_rng(lap_seed), probe_laps)
    return world.run_episode(scenario, world.model_driver(frame_by_frame(model)), lap_seed).oob_frame


def _frontier_entry(search: AnomalySearch, role: str, intensity: float, probe: dict, paper: tuple[int, ...]) -> dict:
    """One frontier; a corruption's `paper_level` is the paper's nearest severity for the set (its
    weakest misbehaving one, its strongest non-misbehaving one), `paper_levels` all of them."""
    entry = {"kind": search.kind, "group": search.group, "circuit": search.circuit, "role": role,
             "intensity": round(intensity, 4), "setting": search.setting(round(intensity, 4))}
    if search.group == "external_filter":
        entry["paper_level"] = (min(paper) if role == "misbehaving" else max(paper)) if paper else None
        entry["paper_levels"] = list(paper)
        entry["beyond_paper"] = intensity > PAPER_LEVELS
    else:
        entry.update(placement=search.placement, position=search.position, side=search.side)
    return {**entry, "oob_rate": probe["oob_rate"], "laps": probe["laps"]}


def calibrated_setting(entries: list[dict], kind: str, circuit: str, role: str, placement: str | None = None) -> str | None:
    """The drive setting calibration found for a kind (at a placement; the first one with that role
    otherwise), or None where it found none."""
    for e in entries:
        if (e["kind"], e["circuit"], e["role"]) == (kind, circuit, role) and placement in (None, e.get("placement")):
            return e["setting"]
    return None
