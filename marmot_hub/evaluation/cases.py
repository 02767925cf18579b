"""What a protocol counts: the cases (positive or negative) cut from a run's recordings (SPEC §10).

A case is a span of frames of one recording [start, end) with the group and outcome it counts
for; the alarms and areas of `protocol.py` only ever look at cases. LeoRover's `per_recording`
protocol makes one case per recording; Dave-2's `per_oob_episode` (MarMot's `ase2022_*` scripts)
cuts the nominal drives into threshold and nominal parts and makes every OOB episode a case.
"""

from __future__ import annotations

import math

import pandas as pd

CASE_COLUMNS = ["dataset", "episode_index", "circuit", "group", "target", "misbehaved", "start", "end", "floor"]
THRESHOLD_SHARE = 0.2  # per_oob_episode: the first 20 % of the nominal frames set the thresholds
NOMINAL_PARTS = 10  # ... and the other 80 % are cut into 10 nominal recordings
MINIMUM_WINDOW = 100  # frames in bounds before an OOB episode for it to count
RESTART_FRAMES = 2  # counting restarts this many frames after the car is back in bounds


def counted_span(case, reaction_frames: int = 0) -> tuple[int, int]:
    """The frames [start, stop) of a case that count when alarms must come `reaction_frames`
    before its end. A misbehaving case ends at its OOB frame; when the cut-off falls before its
    floor (the anomaly onset, or the restart) nothing counts, a miss. At the floor the frames
    before it count, as the reference scripts do (jonayerdi/marmot `process_verdicts_before_oob`:
    nothing only when `index < 0 or index < detection_begin`, else `verdicts[:index]`)."""
    start, end = int(case["start"]), int(case["end"])
    if not case["misbehaved"]:
        return start, end
    stop = end - reaction_frames
    return (start, stop) if stop >= max(int(case["floor"]), start) else (start, start)


def _left_road(episode, start: int, end: int) -> bool:
    """Whether an OOB episode began within [start, end) (a nominal part whose drive left the road)."""
    return any(start <= int(f) < end for f in episode["oob_frames"])


def _case(episode, group: str, misbehaved: bool, start: int, end: int, floor: int) -> dict:
    return {"dataset": episode["dataset"], "episode_index": int(episode["episode_index"]), "circuit": episode["circuit"],
            "group": group, "target": episode.get("target"), "misbehaved": misbehaved, "start": start, "end": end,
            "floor": floor}


def recording_cases(episodes: pd.DataFrame) -> list[dict]:
    """LeoRover (paper §4.6): every recording is one case, up to its first OOB frame when it left
    the road, counted from frame 0 but never cut before the anomaly onset."""
    cases = []
    for _, e in episodes.iterrows():
        onset = 0 if pd.isna(e["onset_frame"]) else max(int(e["onset_frame"]), 0)
        end = int(e["oob_frame"]) if e["misbehaved"] else int(e["num_frames"])
        cases.append(_case(e, e["group"], bool(e["misbehaved"]), 0, end, onset))
    return cases


def oob_episode_spans(oob_frames, recovery_frames) -> list[tuple[int, int]]:
    """[start, oob) of every OOB episode that counts: the car was in bounds for more than
    MINIMUM_WINDOW frames before it (the reference's `index - index_start > 100`), counted from
    RESTART_FRAMES after the recovery from the previous OOB episode."""
    spans, start, recoveries = [], 0, sorted(int(r) for r in recovery_frames)
    for oob in sorted(int(f) for f in oob_frames):
        if oob - start > MINIMUM_WINDOW:
            spans.append((start, oob))
        recovery = next((r for r in recoveries if r > oob), None)
        if recovery is None:
            break
        start = recovery + RESTART_FRAMES
    return spans


def oob_episode_cases(episodes: pd.DataFrame) -> list[dict]:
    """Dave-2 (MarMot's `ase2022_*` scripts): each nominal drive gives a threshold case (its first
    20 % of frames; a threshold drive, where a preset asks for one, all of its frames) and 10 equal nominal cases (the rest; a remainder under one part is left
    out, as the reference's `int(len / parts)`; a part in which the original left the road is filed
    as misbehaving, so that the report shows it, and still counts for the FPR); each anomaly recording gives a misbehaving case per
    counting OOB episode, or, when it never left the road, one non-misbehaving case of all its frames."""
    cases = []
    for _, e in episodes.iterrows():
        n = int(e["num_frames"])
        if e["group"] == "threshold":
            cases.append(_case(e, "threshold", _left_road(e, 0, n), 0, n, 0))
        elif e["group"] == "nominal":
            head = math.ceil(THRESHOLD_SHARE * n)
            spans = [(0, head)] + [(head + k * part, head + (k + 1) * part)
                                   for part in [(n - head) // NOMINAL_PARTS] if part > 0 for k in range(NOMINAL_PARTS)]
            cases += [_case(e, "threshold" if k == 0 else "nominal", _left_road(e, a, b), a, b, a)
                      for k, (a, b) in enumerate(spans)]
        elif not e["misbehaved"]:
            cases.append(_case(e, e["group"], False, 0, n, 0))
        else:
            cases += [_case(e, e["group"], True, start, oob, start)
                      for start, oob in oob_episode_spans(e["oob_frames"], e["recovery_frames"])]
    return cases


PROTOCOLS = {"per_recording": recording_cases, "per_oob_episode": oob_episode_cases}


def protocol_cases(episodes: pd.DataFrame, protocol: str) -> pd.DataFrame:
    """The cases of a run's recordings under a protocol, in recording order."""
    return pd.DataFrame(PROTOCOLS[protocol](episodes.reset_index(drop=True)), columns=CASE_COLUMNS)
