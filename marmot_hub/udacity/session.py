"""What the server does with one simulator connection: for every telemetry frame, run the driving
model, ThirdEye's throttle and the monitors, reply; cut the frames into laps and record each lap.

Recording never keeps the simulator waiting: a finished lap goes to one background thread that
writes it as one LeRobot episode (EpisodeWriter: durable before it is committed, so an interrupted
session keeps every finished lap). The monitors' online scores of each written lap go to
OUT/meta/online_scores.parquet, in the columns of RUN/scores.parquet plus `alarm`.
"""

from __future__ import annotations

import shutil
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from marmot_hub.datasets import EpisodeAnnotation, EpisodeWriter, oob_transitions
from marmot_hub.files import write_parquet_atomic
from marmot_hub.monitors import LiveMonitor
from marmot_hub.udacity.telemetry import STATE_NAMES, TelemetryError, absent_fields, parse_telemetry, steer_message

ONLINE_SCORES = "meta/online_scores.parquet"
SOURCE = "udacity-simulator"
SCORE_COLUMNS = ["monitor", "dataset", "episode_index", "frame_index", "score", "score_filtered", "alarm"]


@dataclass(frozen=True)
class RecordingLabel:
    """What the recorded laps were (the simulator cannot say): annotation fields of every episode."""

    group: str = "nominal"
    circuit: str = "track1"
    anomaly: str | None = None
    severity: str | None = None
    driver: str = ""


class LapRecorder:
    """Laps of a served drive into one dataset folder, one episode each, written in the background."""

    def __init__(self, root: Path, case, label: RecordingLabel, resume: bool = False):
        self.root, self.case, self.label = Path(root), case, label
        self.created = not self.root.exists()
        self.writer = EpisodeWriter(self.root, f"marmot/{self.root.name}", case, STATE_NAMES, resume=resume)
        self.next_index = self.writer.num_episodes  # the episode a new lap becomes (and its monitors' seed)
        scores = self.root / ONLINE_SCORES
        self.scores = [pd.read_parquet(scores)] if resume and scores.is_file() else []
        self.pool, self.pending = ThreadPoolExecutor(1, thread_name_prefix="marmot-record"), []

    def add_lap(self, frames: dict[str, np.ndarray], lap: int, scores: pd.DataFrame) -> Future:
        """Queue one lap (frames: image, state, action, oob); its episode index is `next_index` at the call."""
        label, anomalous = self.label, self.label.group != "nominal"
        frames = {**frames, "anomaly": np.full(len(frames["action"]), anomalous)}
        oob, recovery = oob_transitions(frames["oob"])
        annotation = EpisodeAnnotation(self.case.name, label.group, label.circuit, len(frames["action"]), label.driver,
                                       self.next_index, anomaly=label.anomaly, severity=label.severity,
                                       onset_frame=0 if anomalous else None, oob_frame=oob[0] if oob else None,
                                       oob_frames=oob, recovery_frames=recovery, lap=lap, source=SOURCE)
        self.next_index += 1
        self.pending.append(self.pool.submit(self._write, frames, annotation, scores))
        return self.pending[-1]

    def _write(self, frames, annotation, scores) -> int:
        index = self.writer.add_episode(frames, annotation, self.case.task)
        if not scores.empty:
            self.scores.append(scores.assign(dataset=self.root.name, episode_index=index)[SCORE_COLUMNS])
            write_parquet_atomic(pd.concat(self.scores, ignore_index=True), self.root / ONLINE_SCORES)
        return index

    def close(self) -> list[int]:
        """Wait for every queued lap; their episode indices (an error in a write is raised here). A
        recording this session created and wrote no lap into is removed."""
        self.pool.shutdown(wait=True)
        if self.created and not self.pending:
            shutil.rmtree(self.root, ignore_errors=True)
        return [f.result() for f in self.pending]


class DriveSession:
    """One simulator connection: frames in, commands out, laps recorded."""

    def __init__(self, case, model, monitors: list[LiveMonitor], recorder: LapRecorder | None = None,
                 max_laps: int = 1, log=print):
        self.case, self.model, self.monitors, self.recorder = case, model, monitors, recorder
        self.max_laps, self.log = max_laps, log
        self.frame, self.laps_seen, self.lap, self.obes, self.alarms = 0, 0, None, 0, 0
        self.latency_ms: list[float] = []
        self._episodes = 0  # laps started without a recorder: their monitors' seeds
        self._warned_absent = False

    def connect(self) -> dict[str, str]:
        """The zero command the simulator gets on connecting (it answers with its first frame)."""
        return steer_message(0.0, 0.0, max_laps=self.max_laps)

    def telemetry(self, data) -> tuple[str, dict]:
        """The reply to one telemetry event: ('steer', command) or ('manual', {}) where there is
        nothing to drive from (the simulator is driven by hand, or the frame is bad: logged)."""
        start = time.perf_counter()
        if not data:
            return "manual", {}
        try:
            telemetry = parse_telemetry(data, self.case.image_shape)
        except TelemetryError as exc:
            self.log(f"telemetry frame {self.frame}: {exc}; replied 'manual' (the car keeps its last command)")
            self.frame += 1
            return "manual", {}
        if not self._warned_absent and absent_fields(data):
            self.log(f"telemetry lacks {', '.join(absent_fields(data))} (not ThirdEye's simulator build?): recorded as NaN")
            self._warned_absent = True
        if telemetry.lap != self.lap:
            self._end_lap()
            self._start_lap(telemetry.lap)
        action = np.asarray(self.model.predict(telemetry.image[None])[0], np.float32)
        steering = float(action[self.model.steering_index])
        throttle = self.case.world.car.throttle(steering, telemetry.speed)
        scored = [monitor.step(telemetry.image, action) for monitor in self.monitors]
        self._record(telemetry, action, throttle, scored)
        self.latency_ms.append((time.perf_counter() - start) * 1000)
        raw, filtered, alarm = scored[0] if scored else (0.0, -1.0, False)
        return "steer", steer_message(steering, throttle, -1 if alarm else 1, raw, self.max_laps, filtered)

    def latency(self) -> str:
        """The server's own time per frame (parse, model, monitors, recording), as a log phrase."""
        if not self.latency_ms:
            return "no frame driven"
        ms = np.asarray(self.latency_ms)
        return f"server time per frame median {np.median(ms):.1f} ms, p99 {np.percentile(ms, 99):.1f} ms"

    @property
    def done(self) -> bool:
        """The simulator has driven max_laps laps (it stops then, and so does the server)."""
        return self.laps_seen >= self.max_laps

    def _start_lap(self, lap: int) -> None:
        self.lap, self.laps_seen = lap, self.laps_seen + 1
        seed = self.recorder.next_index if self.recorder is not None else self._episodes
        self._episodes += 1
        for monitor in self.monitors:
            monitor.start_episode(seed)
        self._lap = {"image": [], "state": [], "action": [], "oob": [], "scores": []}
        self._alarming = [False] * len(self.monitors)

    def _record(self, telemetry, action, throttle, scored) -> None:
        lap = self._lap
        index = len(lap["image"])
        lap["image"].append(telemetry.image)
        lap["state"].append([*(telemetry.values[s] for s in STATE_NAMES[:-1]), throttle])
        lap["action"].append(action)
        lap["oob"].append(telemetry.crash)
        lap["scores"].append(scored)
        self.obes += telemetry.crash and not (index and lap["oob"][index - 1])
        for i, (monitor, (raw, filtered, alarm)) in enumerate(zip(self.monitors, scored)):
            if alarm and not self._alarming[i]:
                self.alarms += 1
                self.log(f"alarm: {monitor.monitor.name} at lap {self.lap} frame {index} "
                         f"(filtered score {filtered:.4g} > threshold {monitor.threshold:.4g})")
            self._alarming[i] = alarm
        self.frame += 1

    def _end_lap(self) -> None:
        """Hand the lap driven so far to the recorder (nothing if no frame of it was driven)."""
        if self.lap is None or not self._lap["image"]:
            return
        lap = self._lap
        frames = {"image": np.stack(lap["image"]), "state": np.asarray(lap["state"], np.float32),
                  "action": np.stack(lap["action"]), "oob": np.asarray(lap["oob"], bool)}
        scores = pd.DataFrame([{"monitor": m.monitor.name, "frame_index": t, "score": s[0], "score_filtered": s[1], "alarm": s[2]}
                               for t, row in enumerate(lap["scores"]) for m, s in zip(self.monitors, row)])
        self._lap = {k: [] for k in lap}
        if self.recorder is not None:
            self.recorder.add_lap(frames, self.lap, scores)

    def close(self) -> None:
        """The simulator went away: keep the lap driven so far."""
        self._end_lap()
