"""The MarMot Zenodo recordings (LeoRover) -> one LeRobot dataset per group and circuit.

Layout: recording folders anywhere below SRC (a circuit folder above them names the circuit),
named `data_good.*` (nominal), `data_a_<anomaly>*` (external anomaly: a filter if the name is one
of the 13 corruptions, else environmental) or `data_m_<mutant>*` (internal). Each holds JPEG frames
`<DDMMYYYYHHMM>-img<N>.jpg` (frame order: N), `labels.txt` lines `<image>:(<linear>, <angular>)`
and `events.csv` lines `<event>,<image>` (`anomaly`: onset; `oob` or `collision`: the first
misbehaviour). Everything is checked: a frame without a label, a label or event naming an unknown
image or a line that does not parse stops the import with the file and line before anything is
written (every recording's text files are read first); an image that does not decode stops it
too, and the dataset being built is removed.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from tqdm import tqdm

from marmot_hub.datasets import EpisodeAnnotation
from marmot_hub.errors import MarmotError
from marmot_hub.importers.frames import flags, read_frame, write_dataset
from marmot_hub.sim.corruptions import CORRUPTIONS

FRAME = re.compile(r"^\d{12}-img(\d+)\.jpe?g$", re.IGNORECASE)
LABEL = re.compile(r"^(?P<image>[^:]+):\(\s*(?P<linear>[-+.\deE]+)\s*,\s*(?P<angular>[-+.\deE]+)\s*\)$")
EVENTS = {"anomaly", "oob", "collision"}
STATE_NAMES = ["image_number"]
_CORRUPTION_KEYS = {c.replace("_", ""): c for c in CORRUPTIONS}


def recording_group(name: str) -> tuple[str, str | None]:
    """(group, anomaly) from a recording folder's name."""
    if name.startswith("data_good"):
        return "nominal", None
    for prefix, group in (("data_a_", "external"), ("data_m_", "internal")):
        if name.startswith(prefix):
            anomaly = re.split(r"[.]", name[len(prefix):])[0]
            if group == "internal":
                return group, anomaly
            key = re.sub(r"[^a-z]", "", anomaly.lower())
            corruption = next((c for k, c in _CORRUPTION_KEYS.items() if key.startswith(k)), None)
            return ("external_filter", corruption) if corruption else ("external_environmental", anomaly)
    raise MarmotError(f"{name}: not a MarMot recording folder (expected data_good*, data_a_*, data_m_*)")


def _lines(path: Path):
    if not path.is_file():
        raise MarmotError(f"{path}: missing")
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            yield number, line.strip()


def parse_recording(folder: Path) -> tuple[list[int], list[Path], list[tuple[float, float]], dict]:
    """Frame numbers, image paths, labels in frame order, and first event frames of a recording
    folder: everything but the images, checked."""
    images = {}
    for path in folder.iterdir():
        if path.suffix.lower() in (".jpg", ".jpeg"):
            m = FRAME.match(path.name)
            if not m:
                raise MarmotError(f"{path}: frame name does not match <DDMMYYYYHHMM>-img<N>.jpg")
            n = int(m.group(1))
            if n in images:
                raise MarmotError(f"{path}: frame number {n} also used by {images[n].name}")
            images[n] = path
    if not images:
        raise MarmotError(f"{folder}: no frames")
    order = sorted(images)
    position = {images[n].name: i for i, n in enumerate(order)}
    labels = {}
    for number, line in _lines(folder / "labels.txt"):
        m = LABEL.match(line)
        if not m:
            raise MarmotError(f"{folder / 'labels.txt'}:{number}: expected <image>:(<linear>, <angular>), got {line!r}")
        if m["image"] not in position:
            raise MarmotError(f"{folder / 'labels.txt'}:{number}: label for unknown image {m['image']!r}")
        labels[m["image"]] = (float(m["linear"]), float(m["angular"]))
    unlabelled = [images[n].name for n in order if images[n].name not in labels]
    if unlabelled:
        raise MarmotError(f"{folder / 'labels.txt'}: no label for {len(unlabelled)} frame(s), first {unlabelled[0]}")
    first = {}
    if (folder / "events.csv").exists():
        for number, line in _lines(folder / "events.csv"):
            event, _, image = (part.strip() for part in line.partition(","))
            if event not in EVENTS or image not in position:
                what = f"unknown event {event!r}" if event not in EVENTS else f"unknown image {image!r}"
                raise MarmotError(f"{folder / 'events.csv'}:{number}: {what} (events: {', '.join(sorted(EVENTS))})")
            key = "oob" if event in ("oob", "collision") else event
            first[key] = min(first.get(key, position[image]), position[image])
    return order, [images[n] for n in order], [labels[images[n].name] for n in order], first


def read_recording(folder: Path, case, circuit: str) -> tuple[dict, EpisodeAnnotation]:
    """(frames, annotation) of one recording folder."""
    order, paths, labels, first = parse_recording(folder)
    frames = {
        "image": np.stack([read_frame(path, str(folder), case.image_shape) for path in paths]),
        "state": np.asarray(order, np.float32)[:, None],
        "action": np.asarray(labels, np.float32),
        "anomaly": flags(len(order), first.get("anomaly")),
        "oob": flags(len(order), first.get("oob")),
    }
    group, anomaly = recording_group(folder.name)
    return frames, EpisodeAnnotation(case.name, group, circuit, len(order), f"{case.name} (recorded)", None,
                                     anomaly=anomaly, onset_frame=first.get("anomaly"), oob_frame=first.get("oob"),
                                     source=folder.name)


def import_marmot_zenodo(src: Path, out: Path, case) -> list[Path]:
    """Every recording folder below src into out/<group>-<circuit>/; returns the datasets."""
    src = Path(src)
    folders = sorted(p.parent for p in src.rglob("labels.txt"))
    if not folders:
        raise MarmotError(f"{src}: no MarMot recording folders (folders with a labels.txt)")
    by_dataset: dict[str, list[tuple[Path, str]]] = {}
    for folder in folders:
        parse_recording(folder)  # every text file checked before anything is written
        circuit = folder.parent.relative_to(src).as_posix().replace("/", "-") if folder.parent != src else "unknown"
        by_dataset.setdefault(f"{recording_group(folder.name)[0]}-{circuit}", []).append((folder, circuit))

    def episodes(members):
        for folder, circuit in tqdm(members, desc="import marmot-zenodo", unit="recording"):
            yield read_recording(folder, case, circuit)

    return [write_dataset(Path(out) / name, case, STATE_NAMES, episodes(members)) for name, members in sorted(by_dataset.items())]
