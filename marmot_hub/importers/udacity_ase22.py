"""ThirdEye / SelfOracle Udacity recordings (ASE'22 replication package) -> one LeRobot dataset.

Layout: SRC/driving_log.csv with at least the columns below and the frames under SRC/IMG/ (the
`center` column holds a path, often absolute from the recording machine: its file name is looked
up in SRC/IMG/). One episode per `lap`, frames in `frameId` order. `crashed` turning 1 marks an
out-of-bounds or collision frame and turning 0 again a recovery: the per-frame `oob` flag is
`crashed`, `oob_frame` the first such frame, and every OOB / recovery frame is listed in the
annotation. The group is `nominal` when `sim_name` says so, else `external_environmental` (the
simulator's weather effects). The action is the case study's: Dave-2's steering (the default; its
160x320 frames are kept as they are), or LeoRover's (linear, angular) slots filled with
(throttle, steering_angle) and the frames resized.
"""

from __future__ import annotations

import csv
from pathlib import Path, PureWindowsPath

import numpy as np
from tqdm import tqdm

from marmot_hub.datasets import EpisodeAnnotation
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


def _episode(src: Path, log: Path, rows: list[dict], case) -> tuple[dict, EpisodeAnnotation]:
    rows = sorted(rows, key=lambda r: r["frame"])
    images = []
    for r in rows:
        name = PureWindowsPath(r["center"]).name if "\\" in r["center"] else Path(r["center"]).name
        images.append(read_frame(src / "IMG" / name, f"{log}:{r['line']}", case.image_shape))
    crashed = np.array([r["crashed"] for r in rows], bool)
    changes = np.flatnonzero(np.diff(crashed.astype(int), prepend=0))
    oob = [int(i) for i in changes if crashed[i]]
    recovery = [int(i) for i in changes if not crashed[i]]
    sim = rows[0]["sim_name"]
    nominal = "nominal" in sim.lower()
    frames = {"image": np.stack(images),
              "state": np.asarray([[r[k] for k in STATE_NAMES] for r in rows], np.float32),
              "action": np.asarray([[r[ACTION_COLUMNS[a]] for a in case.action_names] for r in rows], np.float32),
              "anomaly": np.full(len(rows), not nominal), "oob": crashed}
    return frames, EpisodeAnnotation(case.name, "nominal" if nominal else "external_environmental", sim, len(rows),
                                     rows[0]["model"], None, anomaly=None if nominal else sim,
                                     onset_frame=None if nominal else 0, oob_frame=oob[0] if oob else None,
                                     oob_frames=oob, recovery_frames=recovery, lap=rows[0]["lap"], source=log.name)


def import_udacity_ase22(src: Path, out: Path, case) -> list[Path]:
    """SRC/driving_log.csv and SRC/IMG/ into out/udacity-<SRC name>/, one episode per lap."""
    src = Path(src)
    log = src / "driving_log.csv"
    rows = _rows(log)
    laps = {}
    for r in rows:
        laps.setdefault(r["lap"], []).append(r)
    episodes = (_episode(src, log, laps[lap], case) for lap in tqdm(sorted(laps), desc="import udacity-ase22", unit="lap"))
    return [write_dataset(Path(out) / f"udacity-{src.name}", case, STATE_NAMES, episodes)]
