"""ThirdEye / SelfOracle Udacity recordings (ASE'22 replication package) -> LeRobot datasets.

SRC is one recording (SRC/driving_log.csv with at least the columns below and the frames under
SRC/IMG/; the `center` column holds a path, often absolute from the recording machine: its file
name is looked up in IMG/) or a whole download, where every folder below SRC holding a
driving_log.csv is one recording. One episode per `lap`, frames in `frameId` order. `crashed`
turning 1 marks an out-of-bounds or collision frame and turning 0 again a recovery: the per-frame
`oob` flag is `crashed`, `oob_frame` the first such frame, and every OOB / recovery frame is
listed in the annotation. The group and anomaly come from the folder's name as ThirdEye names its
runs (else from `sim_name`): `mutants/udacity_<operator>_mutated0_MP_<parameters>` internal, the
mutant driving; `*DayNight*` and `*-<fog|rain|snow>[-<intensity>]` weather (external_environmental);
`*nominal*` / `*Normal*` nominal. One dataset per recording. The action is the case study's: Dave-2's steering (the default; its
160x320 frames are kept as they are), or LeoRover's (linear, angular) slots filled with
(throttle, steering_angle) and the frames resized.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path, PureWindowsPath

import numpy as np
from tqdm import tqdm

from marmot_hub.datasets import EpisodeAnnotation, oob_transitions
from marmot_hub.errors import MarmotError
from marmot_hub.importers.frames import read_frame, write_dataset

COLUMNS = ["frameId", "model", "anomaly_detector", "threshold", "sim_name", "lap", "waypoint", "loss", "cte",
           "steering_angle", "throttle", "brake", "speed", "crashed", "center", "tot_OBEs", "tot_crashes"]
STATE_NAMES = ["cte", "speed", "waypoint", "loss"]
ACTION_COLUMNS = {"steering": "steering_angle", "linear": "throttle", "angular": "steering_angle"}  # our action -> log column


def _rows(log: Path) -> list[dict]:
    if not log.is_file():
        raise MarmotError(f"{log}: missing (expected the ThirdEye/SelfOracle driving_log.csv)")
    with open(log, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise MarmotError(f"{log}: missing column(s) {', '.join(missing)}")
        rows = []
        for line, row in enumerate(reader, 2):
            try:
                parsed = {"frame": int(float(row["frameId"])), "lap": int(float(row["lap"])),
                          "crashed": int(float(row["crashed"])) != 0,
                          **{k: float(row[k]) for k in ("steering_angle", "throttle", "cte", "speed", "waypoint", "loss")}}
            except (TypeError, ValueError):
                raise MarmotError(f"{log}:{line}: unparseable row (frameId, lap, crashed and the numeric columns must be numbers)") from None
            rows.append({**parsed, "line": line, "center": row["center"], "sim_name": row["sim_name"], "model": row["model"]})
    if not rows:
        raise MarmotError(f"{log}: no rows")
    return rows


WEATHER = re.compile(r"(?<![a-z])(fog|rain|snow)(?:-(\d+))?(?![a-z])", re.IGNORECASE)  # not in "retrain"
MUTANT = re.compile(r"udacity_(.+?)_mutated\d+_MP_(.+)", re.IGNORECASE)


def recording_kind(name: str) -> dict | None:
    """Group, anomaly and severity that a ThirdEye run name says (None: it says none); a mutant's
    name also says who drove."""
    mutant = MUTANT.search(name)
    if mutant:
        return {"group": "internal", "anomaly": mutant.group(1), "severity": mutant.group(2), "driver": name}
    if "daynight" in name.lower():
        return {"group": "external_environmental", "anomaly": "daynight", "severity": None}
    weather = WEATHER.search(name)
    if weather:
        return {"group": "external_environmental", "anomaly": weather.group(1).lower(), "severity": weather.group(2)}
    if re.search("nominal|normal", name, re.IGNORECASE):
        return {"group": "nominal", "anomaly": None, "severity": None}
    return None


def _episode(src: Path, log: Path, rows: list[dict], case) -> tuple[dict, EpisodeAnnotation]:
    rows = sorted(rows, key=lambda r: r["frame"])
    images = []
    for r in rows:
        name = PureWindowsPath(r["center"]).name if "\\" in r["center"] else Path(r["center"]).name
        images.append(read_frame(src / "IMG" / name, f"{log}:{r['line']}", case.image_shape))
    crashed = np.array([r["crashed"] for r in rows], bool)
    oob, recovery = oob_transitions(crashed)
    sim = rows[0]["sim_name"]
    kind = recording_kind(src.name) or recording_kind(sim)
    if kind is None:
        raise MarmotError(f"{src}: neither the folder name nor sim_name {sim!r} says what was recorded "
                          "(expected ThirdEye's names: *nominal*, *-fog|rain|snow[-N]*, *DayNight*, udacity_<op>_mutated0_MP_*)")
    anomalous = kind["group"] != "nominal"
    frames = {"image": np.stack(images),
              "state": np.asarray([[r[k] for k in STATE_NAMES] for r in rows], np.float32),
              "action": np.asarray([[r[ACTION_COLUMNS[a]] for a in case.action_names] for r in rows], np.float32),
              "anomaly": np.full(len(rows), anomalous), "oob": crashed}
    return frames, EpisodeAnnotation(case.name, kind["group"], sim, len(rows), kind.get("driver", rows[0]["model"]), None,
                                     anomaly=kind["anomaly"], severity=kind["severity"],
                                     onset_frame=0 if anomalous else None, oob_frame=oob[0] if oob else None,
                                     oob_frames=oob, recovery_frames=recovery, lap=rows[0]["lap"], source=log.name)


def import_udacity_ase22(src: Path, out: Path, case) -> list[Path]:
    """Every recording below SRC (or SRC itself) into out/udacity-<its path below SRC>/, one episode per lap."""
    src = Path(src)
    if not src.is_dir():
        raise MarmotError(f"{src}: no such folder")
    folders = [src] if (src / "driving_log.csv").is_file() else sorted(p.parent for p in src.rglob("driving_log.csv"))
    if not folders:
        raise MarmotError(f"{src}: no driving_log.csv in it or below it (expected a ThirdEye/SelfOracle recording)")
    names = {folder: "udacity-" + ("-".join(folder.relative_to(src).parts) if folder != src else src.name) for folder in folders}
    taken = [name for name in names.values() if (Path(out) / name).exists()]
    if taken:
        raise MarmotError(f"{Path(out) / taken[0]}: exists; import into a new folder")
    return [_import_recording(folder, Path(out) / names[folder], case) for folder in tqdm(folders, desc="import udacity-ase22", unit="recording")]


def _import_recording(src: Path, root: Path, case) -> Path:
    log = src / "driving_log.csv"
    rows = _rows(log)
    laps = {}
    for r in rows:
        laps.setdefault(r["lap"], []).append(r)
    return write_dataset(root, case, STATE_NAMES, (_episode(src, log, laps[lap], case) for lap in sorted(laps)))
