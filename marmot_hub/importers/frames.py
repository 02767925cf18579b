"""What both importers share: decoding a camera image into our frame, and writing episodes."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np

from marmot_hub.datasets import EpisodeWriter
from marmot_hub.errors import MarmotError

IMPORT_TASK = "Follow the lane (imported recording)."


def decode_frame(data: bytes, shape: tuple[int, ...]) -> np.ndarray | None:
    """Encoded image bytes (JPEG, PNG) as uint8 RGB of the case study's camera shape (resized with
    area averaging if the recording camera's differs); None where they do not decode."""
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
    if image is None:
        return None
    if image.shape[:2] != tuple(shape[:2]):
        image = cv2.resize(image, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_frame(path: Path, where: str, shape: tuple[int, ...]) -> np.ndarray:
    """An image file as a frame (decode_frame), or a clear error naming where it was referenced."""
    try:
        frame = decode_frame(Path(path).read_bytes(), shape)
    except OSError:
        frame = None
    if frame is None:
        raise MarmotError(f"{where}: image {path} is missing or does not decode")
    return frame


def write_dataset(root: Path, case, state_names: list[str], episodes) -> Path:
    """(frames, EpisodeAnnotation) pairs of a case study, read one at a time from an iterable, as
    one dataset at root: built in a temporary folder, renamed when complete, removed if anything fails."""
    root = Path(root)
    if root.exists():
        raise MarmotError(f"{root}: exists; import into a new folder")
    tmp = root.with_name(f".{root.name}.import-tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        with EpisodeWriter(tmp, f"marmot/{root.name}", case, state_names) as writer:
            for frames, annotation in episodes:
                writer.add_episode(frames, annotation, IMPORT_TASK)
        tmp.rename(root)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return root


def flags(n: int, start: int | None) -> np.ndarray:
    """Per-frame bool flags, True from `start` on (none if start is None)."""
    out = np.zeros(n, bool)
    if start is not None:
        out[start:] = True
    return out
