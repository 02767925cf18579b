"""`marmot score`: every monitor on every evaluation episode of a run (SPEC §7).

Reads the run's evaluation datasets and models, writes RUN/episodes.parquet, RUN/scores.parquet
and RUN/cost.json. Each dataset's scores are kept in RUN/.scores/ once complete, so an interrupted
scoring resumes with the next dataset. The driving model's recorded command (`action`) is the
MR monitors' source output: the rover computed it anyway, so only follow-ups need inference.
"""

from __future__ import annotations

import json
import shutil
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from marmot_hub.datasets import check_dataset, iter_episodes, read_episodes
from marmot_hub.errors import MarmotError
from marmot_hub.executor import SERIAL, Executor, Task
from marmot_hub.files import write_json_atomic, write_parquet_atomic
from marmot_hub.models import ModelIndex
from marmot_hub.monitors import (MONITOR_NAMES, RELATIONS, MetamorphicSuite, MonitorContext, MonitorUnavailable, ar_filter,
                                 build_monitor, checked_scores, get_mr)
from marmot_hub.monitors.cost import online_cost

EPISODE_COLUMNS = ["dataset", "episode_index", "circuit", "group", "anomaly", "severity", "onset_frame", "oob_frame",
                   "misbehaved", "num_frames", "driver", "target", "seed", "oob_frames", "recovery_frames"]
PARTS = ".scores"
COST_FRAMES = 30


def evaluation_datasets(run: Path) -> list[Path]:
    """The run's recorded datasets other than the training ones (by their episodes' group)."""
    roots = sorted(p.parent.parent for p in (Path(run) / "datasets").glob("*/meta/info.json"))
    found = [r for r in roots if any(e.get("group") != "training" for e in read_episodes(r))]
    if not found:
        raise MarmotError(f"{Path(run) / 'datasets'}: no evaluation datasets (run `marmot benchmark` or record them first)")
    return found


def episodes_table(run: Path) -> pd.DataFrame:
    """One row per evaluation episode (SPEC §7), from the datasets' own annotations; every dataset is
    checked first (check_dataset), so a corrupt one stops scoring and evaluation before they write."""
    rows = []
    for root in evaluation_datasets(run):
        for a in check_dataset(root)["episodes"]:
            first = [] if a["oob_frame"] is None else [a["oob_frame"]]
            rows.append({"dataset": root.name, "misbehaved": a["oob_frame"] is not None,
                         **{k: a.get(k) for k in EPISODE_COLUMNS if k not in ("dataset", "misbehaved")},
                         # every OOB episode's first frame and the first frame back in bounds after it
                         "oob_frames": a.get("oob_frames") or first, "recovery_frames": a.get("recovery_frames") or []})
    table = pd.DataFrame(rows, columns=EPISODE_COLUMNS)
    table["severity"] = table["severity"].map(lambda v: None if v is None else str(v))
    for column in ("onset_frame", "oob_frame"):
        table[column] = table[column].astype("Int64")
    return table


class DriverMonitors:
    """The monitors watching one driving model, built once; every registered MR among them goes
    through one batched MetamorphicMonitor (each relation keeps its own random stream, so its scores are the ones
    the single-MR monitor gives). A monitor that has no models for a mutant driver is left out of its
    drives and named in `unscored`."""

    def __init__(self, specs: list[str], context: MonitorContext, original: bool):
        mrs = [s for s in specs if s in RELATIONS]
        self.suite = MetamorphicSuite(context.load(context.driver), [get_mr(n) for n in mrs]) if mrs else None
        self.others, self.unscored = [], []
        for spec in (s for s in specs if s not in RELATIONS):
            try:
                self.others.append(build_monitor(spec, context))
            except MonitorUnavailable:
                if original:
                    raise
                self.unscored.append(spec)

    def score(self, frames: np.ndarray, actions: np.ndarray, seed: int, episode: str) -> dict[str, np.ndarray]:
        """Raw scores of one episode by monitor name, checked (NaN or a wrong length is an error)."""
        out = self.suite.score(frames, actions, seed) if self.suite is not None else {}
        for monitor in self.others:
            try:
                out[monitor.name] = monitor.score(frames, actions, seed)
            except MarmotError:
                raise
            except Exception as exc:
                raise MarmotError(f"monitor {monitor.name}, episode {episode}: {type(exc).__name__}: {exc}") from None
        return {name: checked_scores(name, s, len(frames), episode) for name, s in out.items()}


@lru_cache(maxsize=1)
def _driver_monitors(specs: tuple[str, ...], models: str, driver: str | None, stamp: int) -> DriverMonitors:
    return DriverMonitors(list(specs), MonitorContext(Path(models), driver), driver is None)


def driver_monitors(specs: list[str], models: Path, driver: str | None) -> DriverMonitors:
    """One driver's monitors, built once per process (one driver's in memory at a time: datasets are
    grouped by driver; built again when the run's model index changes)."""
    index = Path(models) / "index.json"
    return _driver_monitors(tuple(specs), str(models), driver, index.stat().st_mtime_ns if index.is_file() else 0)


def score_dataset(root: Path, specs: list[str], models: Path) -> tuple[pd.DataFrame, dict[str, list[str]]]:
    """Scores (SPEC §7) of every episode of one dataset by the given monitors (a task), and the
    monitors left out of some drivers' drives: {monitor: [driver, ...]}."""
    parts, unscored = [], {}
    for annotation, frames in tqdm(iter_episodes(root), total=len(read_episodes(root)), desc=f"score {root.name}",
                                   unit="episode", leave=False):
        driver = annotation.get("driver")  # None: the run's original driving model
        monitors = driver_monitors(specs, models, driver)
        for spec in monitors.unscored:
            if driver not in unscored.setdefault(spec, []):
                unscored[spec].append(driver)
        episode = f"{root.name}/{annotation['episode_index']}"
        for name, raw in monitors.score(frames["image"], frames["action"], annotation["seed"], episode).items():
            parts.append(pd.DataFrame({"monitor": name, "dataset": root.name, "episode_index": annotation["episode_index"],
                                       "frame_index": frames["frame_index"], "score": raw, "score_filtered": ar_filter(raw)}))
    return pd.concat(parts, ignore_index=True), unscored


def measure_cost(specs: list[str], run: Path, frames: np.ndarray) -> dict[str, dict]:
    """Online cost of each monitor watching the original driving model, one frame at a time."""
    context, cost = MonitorContext(Path(run) / "models"), {}
    for spec in specs:
        monitor = build_monitor(spec, context)
        monitor.start_episode(0)
        cost[monitor.name] = online_cost(monitor.score_frame, frames[:COST_FRAMES])
    return cost


def score_run(run: Path, specs: list[str] = list(MONITOR_NAMES), executor: Executor = SERIAL) -> pd.DataFrame:
    """Score the run's evaluation episodes with `specs` (names or module:factory); merges into
    RUN/scores.parquet, replacing earlier scores of the same monitors. Returns the scores."""
    run = Path(run)
    episodes = episodes_table(run)
    ModelIndex(run / "models").check()  # a model the index names but lacks fails before any work
    for spec in specs:  # a name or import that fails does so before any work
        if spec not in RELATIONS:
            build_monitor(spec, MonitorContext(run / "models"))
    parts_dir = run / PARTS / "-".join(sorted(s.replace(":", "_").replace("/", "_") for s in specs))
    parts_dir.mkdir(parents=True, exist_ok=True)
    roots = evaluation_datasets(run)
    todo = [root for root in roots if not (parts_dir / f"{root.name}.parquet").is_file()]
    unscored: dict[str, list[str]] = {}
    tasks = [Task(root.name, score_dataset, (root, list(specs), run / "models")) for root in todo]
    for root, (table, left_out) in tqdm(zip(todo, executor.map(tasks)), total=len(todo), desc="score", unit="dataset"):
        write_parquet_atomic(table, parts_dir / f"{root.name}.parquet")
        for spec, drivers in left_out.items():
            unscored.setdefault(spec, []).extend(d for d in drivers if d not in unscored[spec])
    for monitor, drivers in unscored.items():
        tqdm.write(f"{monitor}: not scored on the drives of {len(drivers)} mutant(s) without its models "
                   f"({', '.join(drivers[:3])}{', ...' if len(drivers) > 3 else ''})")
    new = pd.concat([pd.read_parquet(parts_dir / f"{root.name}.parquet") for root in roots], ignore_index=True)
    _driver_monitors.cache_clear()
    nominal = episodes.loc[episodes["group"].isin(["threshold", "nominal"]), "dataset"]
    if nominal.empty:
        raise MarmotError(f"{run / 'datasets'}: no threshold or nominal recording to measure the monitors' cost on")
    first = next(iter_episodes(run / "datasets" / nominal.iloc[0]))[1]["image"]
    cost_file = run / "cost.json"
    cost = json.loads(cost_file.read_text()) if cost_file.is_file() else {}
    cost.update(measure_cost(specs, run, first))
    scores_file = run / "scores.parquet"
    if scores_file.is_file():
        old = pd.read_parquet(scores_file)
        new = pd.concat([old[~old["monitor"].isin(new["monitor"].unique())], new], ignore_index=True)
    write_parquet_atomic(episodes, run / "episodes.parquet")
    write_parquet_atomic(new, scores_file)
    write_json_atomic(cost_file, cost)
    shutil.rmtree(parts_dir, ignore_errors=True)
    return new
