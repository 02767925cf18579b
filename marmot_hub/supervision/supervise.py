"""`marmot supervise`: every evaluation scenario of a run driven again with a monitor in the loop
and a safety action on its alarms; what the actions prevent and what they cost, in
RUN/supervision.json.

Reads the run's evaluation datasets (each annotation holds its whole scenario and seed), models,
scores.parquet and metrics.json (the monitors' thresholds). A supervised drive is the recorded one
up to the frame its action first takes effect (first alarm + latency); a scenario whose recorded
scores never cross the threshold is the recorded drive, and the others are driven again from the
start with the recorded commands and scores up to that frame (`RecordedPrefix`), the model from
there. Thresholds are swept (`scales` x the run's) for the safety-availability frontier.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from marmot_hub.case_studies import get_case_study, run_case_study
from marmot_hub.datasets import episode_commands, read_episodes
from marmot_hub.errors import MarmotError
from marmot_hub.evaluation import EPISODE_COLUMNS, SCORE_COLUMNS, read_result_table
from marmot_hub.executor import SERIAL, Executor, Task
from marmot_hub.files import RUN_LOCK, locked, write_json_atomic
from marmot_hub.models import shared_model
from marmot_hub.monitors import LiveMonitor, MonitorContext, ar_filter, build_monitor
from marmot_hub.sim.drivers import frame_by_frame
from marmot_hub.supervision.actions import ACTIONS, FREE, build_action
from marmot_hub.supervision.driver import RecordedPrefix, SupervisedDriver

SUPERVISION_FILE = "supervision.json"
SCALES = (0.5, 0.75, 1.0, 1.5, 2.0)
LATENCY_S = 0.2  # the default reaction latency of the vehicle
FILTER_K = 10  # SelfOracle's AR filter, as in scoring


@dataclass
class SupervisionConfig:
    monitors: list[str]
    actions: list[str] = field(default_factory=lambda: list(ACTIONS))
    latency: int | None = None  # frames from alarm to effect (None: LATENCY_S of the case study's frames)
    scales: tuple[float, ...] = SCALES  # thresholds swept, as multiples of the run's


@dataclass(frozen=True)
class RecordedDrive:
    """One recorded evaluation drive, as the supervisor needs it."""

    dataset: str
    episode_index: int
    circuit: str
    group: str
    misbehaved: bool
    driver: str
    seed: int
    scenario: dict
    oob_frame: int | None
    oob_episodes: int
    frames: int
    progress: float  # laps the recorded drive covered


def supervised_drive(case_name: str, models: str, monitor_spec: str, drive: RecordedDrive, threshold: float, action: str,
                     latency: int, prefix: RecordedPrefix | None = None):
    """Drive one scenario with the monitor online and the action on its alarms: (episode, driver)."""
    case = get_case_study(case_name)
    world, model = case.world, shared_model(Path(models) / drive.driver)
    monitor = LiveMonitor(_monitor(monitor_spec, models, drive.driver), threshold, FILTER_K)
    driver = SupervisedDriver(world.model_driver(frame_by_frame(model)), world.expert(), monitor,
                              build_action(action, latency, case.fps), drive.seed, prefix)
    episode = world.run_episode(world.scenario_from_record(drive.scenario), driver, drive.seed)
    return episode, driver


@lru_cache(maxsize=1)
def _monitor(spec: str, models: str, driver: str):
    """One monitor in memory at a time (the tasks of a monitor and driver come in a row)."""
    return build_monitor(spec, MonitorContext(Path(models), driver))


def _outcome(episode, driver: SupervisedDriver) -> dict:
    return {"oob": bool(episode.oob_frames), "oob_frame": episode.oob_frames[0] if episode.oob_frames else None,
            "oob_episodes": len(episode.oob_frames), "stopped": episode.stopped, "frames": episode.num_frames,
            "progress": float(episode.frames["state"][-1, 3]), "interventions": driver.action.interventions,
            "intervened_frames": sum(c != FREE for c in driver.controls)}


def supervise_scenario(case_name: str, models: str, monitor_spec: str, drive: RecordedDrive, threshold: float, latency: int,
                       combos: list[tuple[str, float, int]], actions: np.ndarray, scores: np.ndarray) -> list[dict]:
    """The re-drives of one scenario (a task): one outcome per (action, scale, first alarm frame)."""
    out, final = [], {}
    for action, scale, alarm in combos:
        effect = alarm + latency
        if (action, effect) in final:  # what a final action does depends on its first effect frame alone
            out.append(final[action, effect])
            continue
        prefix = RecordedPrefix(effect, actions, scores,
                                int(np.random.SeedSequence([drive.seed, effect]).generate_state(1)[0]))
        episode, driver = supervised_drive(case_name, models, monitor_spec, drive, scale * threshold, action, latency, prefix)
        out.append(_outcome(episode, driver))
        if driver.action.final:
            final[action, effect] = out[-1]
    return out


def recorded_drives(run: Path) -> tuple[list[RecordedDrive], dict]:
    """Every evaluation drive of the run but the threshold ones, with what the recording did, and
    the recorded commands and states by dataset and episode."""
    episodes = read_result_table(run / "episodes.parquet", EPISODE_COLUMNS)
    episodes = episodes[episodes["group"] != "threshold"]
    found, commands = [], {}
    for dataset in sorted(set(episodes["dataset"])):
        commands[dataset] = episode_commands(run / "datasets" / dataset)
    annotations = {(d, a["episode_index"]): a for d in commands for a in read_episodes(run / "datasets" / d)}
    for row in episodes.itertuples():
        a = annotations[row.dataset, row.episode_index]
        state = commands[row.dataset][row.episode_index]["state"]
        found.append(RecordedDrive(row.dataset, int(row.episode_index), row.circuit, row.group, bool(row.misbehaved), a["driver"],
                              int(a["seed"]), a["scenario"], None if pd.isna(row.oob_frame) else int(row.oob_frame),
                              len(row.oob_frames), int(row.num_frames), float(state[-1, 3])))
    return found, commands


def supervise_run(run: Path, config: SupervisionConfig, executor: Executor = SERIAL) -> dict:
    """Supervise every evaluation scenario of a scored, evaluated run with each monitor and action;
    merges into RUN/supervision.json (replacing earlier results of the same monitor, action and
    latency) and returns it."""
    run = Path(run)
    case = run_case_study(run)
    with locked(run / RUN_LOCK, busy=f"{run}: a marmot benchmark is running on this run", shared=True):
        return _supervise_run(run, case, config, executor)


def _supervise_run(run: Path, case, config: SupervisionConfig, executor: Executor) -> dict:
    latency = case.frames(LATENCY_S) if config.latency is None else config.latency
    for action in config.actions:
        build_action(action, latency, case.fps)
    metrics_file = run / "metrics.json"
    if not metrics_file.is_file():
        raise MarmotError(f"{metrics_file}: missing (run `marmot evaluate --run {run}` first)")
    thresholds = json.loads(metrics_file.read_text())["thresholds"]
    scores = read_result_table(run / "scores.parquet", SCORE_COLUMNS)
    recorded, commands = recorded_drives(run)
    names = {spec: build_monitor(spec, MonitorContext(run / "models")).name for spec in config.monitors}
    for spec, name in names.items():  # all checked before any drive is written
        if thresholds.get(name) is None:
            raise MarmotError(f"monitor {spec!r}: no threshold in {metrics_file} (evaluate it first: "
                              f"`marmot evaluate --run {run} --monitor {spec}`)")
    models, result = str(run / "models"), None
    for spec, name in names.items():
        raw = {key: rows.sort_values("frame_index")["score"].to_numpy(np.float64)
               for key, rows in scores[scores["monitor"] == name].groupby(["dataset", "episode_index"])}
        drives = _supervise_monitor(case, models, spec, name, thresholds[name], latency, config, recorded, commands, raw,
                                    executor)
        result = _write(run, case, thresholds, drives)  # each monitor's drives kept as soon as they are done
    return result


def _supervise_monitor(case, models, spec, name, threshold, latency, config, recorded, commands, raw, executor) -> list[dict]:
    """One monitor's supervised drives: the recorded outcome where its action never takes effect, re-drives elsewhere."""
    rows, tasks, pending = [], [], []
    for drive in recorded:
        key = (drive.dataset, drive.episode_index)
        if key not in raw:  # the monitor has no models for this driver: not scored, not supervised
            continue
        filtered = ar_filter(raw[key], FILTER_K)
        combos = []
        for action in config.actions:
            for scale in config.scales:
                above = np.flatnonzero(filtered > scale * threshold)
                base = {"monitor": name, "action": action, "latency": latency, "scale": scale, "dataset": drive.dataset,
                        "episode_index": drive.episode_index, "circuit": drive.circuit, "group": drive.group,
                        "misbehaved": drive.misbehaved, "recorded_oob_frame": drive.oob_frame,
                        "recorded_oob_episodes": drive.oob_episodes, "recorded_frames": drive.frames,
                        "recorded_progress": drive.progress, "first_alarm": int(above[0]) if len(above) else None}
                if len(above) and above[0] + latency < drive.frames:
                    combos.append((action, scale, int(above[0])))
                    pending.append(base)
                else:  # no alarm, or none the vehicle could react to before the recording ended: the recorded drive
                    rows.append({**base, "redriven": False, "oob": drive.oob_frame is not None, "oob_frame": drive.oob_frame,
                                 "oob_episodes": drive.oob_episodes, "stopped": False, "frames": drive.frames,
                                 "progress": drive.progress, "interventions": 0, "intervened_frames": 0})
        if combos:
            tasks.append(Task(f"{name}/{drive.dataset}/{drive.episode_index}", supervise_scenario,
                              (case.name, models, spec, drive, threshold, latency, combos,
                               commands[drive.dataset][drive.episode_index]["action"], raw[key])))
    done = [o for outcomes in tqdm(executor.map(tasks), total=len(tasks), desc=f"supervise {name}", unit="scenario")
            for o in outcomes]
    rows += [{**base, "redriven": True, **outcome} for base, outcome in zip(pending, done)]
    return rows


def _write(run: Path, case, thresholds: dict, drives: list[dict]) -> dict:
    """Merge the drives into RUN/supervision.json (a monitor, action and latency supervised again
    replace their old ones); one writer at a time, so supervisors of other monitors may run beside."""
    file = run / SUPERVISION_FILE
    with locked(run / ".supervision.lock"):
        old = json.loads(file.read_text()) if file.is_file() else {"drives": [], "thresholds": {}}
        replaced = {(d["monitor"], d["action"], d["latency"]) for d in drives}
        drives = [d for d in old["drives"] if (d["monitor"], d["action"], d["latency"]) not in replaced] + drives
        drives.sort(key=lambda d: (d["monitor"], d["action"], d["latency"], d["scale"], d["dataset"], d["episode_index"]))
        thresholds = {**old["thresholds"], **thresholds}
        result = {"case_study": case.name, "fps": case.fps,
                  "thresholds": {m: thresholds[m] for m in sorted({d["monitor"] for d in drives})},
                  "results": summarize(drives, case.fps), "drives": drives}
        write_json_atomic(file, result)
    return result


def summarize(drives: list[dict], fps: int) -> list[dict]:
    """Per monitor, action, latency, threshold scale, circuit and group (and `all` circuits and
    groups pooled): failures prevented and still happening on the misbehaving scenarios, and what
    supervision cost on the others (interventions per lap, laps and seconds lost, new failures)."""
    table = pd.DataFrame(drives)
    keys = ["monitor", "action", "latency", "scale"]
    out = []
    pooled = [table, table.assign(circuit="all"), table.assign(circuit="all", group="all")]
    for rows in pooled:
        for (monitor, action, latency, scale, circuit, group), cell in rows.groupby([*keys, "circuit", "group"], sort=True):
            failing, other = cell[cell["misbehaved"]], cell[~cell["misbehaved"]]
            prevented = failing[~failing["oob"]]
            warning = (prevented["recorded_oob_frame"] - prevented["first_alarm"]) / fps
            laps = float(other["recorded_progress"].sum())
            out.append({"monitor": monitor, "action": action, "latency": int(latency), "scale": float(scale),
                        "circuit": circuit, "group": group, "failures": len(failing), "prevented": len(prevented),
                        "prevented_rate": len(prevented) / len(failing) if len(failing) else None,
                        "still_failing": int(failing["oob"].sum()),
                        "oob_episodes": int(failing["oob_episodes"].sum()),
                        "recorded_oob_episodes": int(failing["recorded_oob_episodes"].sum()),
                        "alarm_to_averted_oob_s": float(warning.mean()) if len(warning) else None,
                        "other_scenarios": len(other), "other_laps": laps,
                        "interventions": int(other["interventions"].sum()),
                        "interventions_per_lap": float(other["interventions"].sum() / laps) if laps else None,
                        "intervened_s": float(other["intervened_frames"].sum() / fps),
                        "laps_lost": float((other["recorded_progress"] - other["progress"]).clip(lower=0).sum()),
                        "seconds_lost": float((other["frames"] - other["recorded_frames"]).clip(lower=0).sum() / fps),
                        "new_failures": int((other["oob"]).sum()), "stopped": int(other["stopped"].sum())})
    return out
