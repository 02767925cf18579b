"""Whole recordings as numpy arrays: decoded once, frames kept as uint8 (never whole as float)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from marmot_hub.datasets.recording import load_dataset

IMAGE_KEY = "observation.images.front"


def read_frames(path: Path) -> dict[str, np.ndarray]:
    """Every frame of a dataset folder: image uint8 (N,120,160,3), state, action, anomaly, oob,
    episode_index, frame_index, in recording order. Reads through LeRobotDataset, decodes the
    stored PNGs directly (much faster than per-item torch conversion)."""
    table = load_dataset(path).hf_dataset.data
    images = np.empty((table.num_rows, 120, 160, 3), np.uint8)
    for i, cell in enumerate(table.column(IMAGE_KEY).to_pylist()):
        decoded = cv2.imdecode(np.frombuffer(cell["bytes"], np.uint8), cv2.IMREAD_COLOR)
        if decoded is None or decoded.shape != images.shape[1:]:
            raise ValueError(f"{path}: frame {i} of {IMAGE_KEY} does not decode to a 120x160 RGB image")
        cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB, dst=images[i])

    def column(name, dtype):
        return np.asarray(table.column(name).to_pylist(), dtype)

    return {
        "image": images,
        "state": column("observation.state", np.float32),
        "action": column("action", np.float32),
        "anomaly": column("anomaly", bool).reshape(-1),
        "oob": column("oob", bool).reshape(-1),
        "episode_index": column("episode_index", np.int64),
        "frame_index": column("frame_index", np.int64),
    }


def dataset_fingerprint(path: Path) -> str:
    """sha256 of a dataset's data files: the revision a model was trained on, for its card."""
    digest = hashlib.sha256()
    for file in sorted(Path(path).glob("data/**/*.parquet")):
        digest.update(file.relative_to(path).as_posix().encode())
        digest.update(file.read_bytes())
    return digest.hexdigest()
