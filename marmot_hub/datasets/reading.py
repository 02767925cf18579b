"""Whole recordings as numpy arrays: decoded once, frames kept as uint8 (never whole as float)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from marmot_hub.datasets.recording import load_dataset, read_episodes
from marmot_hub.errors import CorruptFile

IMAGE_KEY = "observation.images.front"
CAMERAS = {"image": IMAGE_KEY, "image_left": "observation.images.left", "image_right": "observation.images.right"}


def _decode(path: Path, table, shape: tuple[int, ...], rows: np.ndarray) -> dict[str, np.ndarray]:
    """The given rows of a dataset's table as arrays; images of the dataset's shape decoded from
    their stored PNGs (much faster than LeRobotDataset's per-item torch conversion), side cameras
    too where the dataset has them."""
    part = table.take(rows)
    cameras = {}
    for name, key in CAMERAS.items():
        if key not in part.column_names:
            continue
        images = cameras[name] = np.empty((len(rows), *shape), np.uint8)
        for i, cell in enumerate(part.column(key).to_pylist()):
            decoded = cv2.imdecode(np.frombuffer(cell["bytes"], np.uint8), cv2.IMREAD_COLOR)
            if decoded is None or decoded.shape != images.shape[1:]:
                raise CorruptFile(f"{path}: frame {int(rows[i])} of {key} does not decode to a "
                                 f"{shape[0]}x{shape[1]} RGB image")
            cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB, dst=images[i])

    def column(name, dtype):
        return np.asarray(part.column(name).to_pylist(), dtype)

    return {
        **cameras,
        "state": column("observation.state", np.float32).reshape(len(rows), -1),
        "action": column("action", np.float32).reshape(len(rows), -1),
        "anomaly": column("anomaly", bool).reshape(-1),
        "oob": column("oob", bool).reshape(-1),
        "episode_index": column("episode_index", np.int64),
        "frame_index": column("frame_index", np.int64),
    }


def _table(path: Path):
    """The pyarrow table under the LeRobotDataset's `datasets` wrapper, and the camera image shape."""
    dataset = load_dataset(path)
    return dataset.hf_dataset.data.table, tuple(dataset.meta.features[IMAGE_KEY]["shape"])


def read_frames(path: Path) -> dict[str, np.ndarray]:
    """Every frame of a dataset folder: image uint8 (N,H,W,3) (and image_left, image_right where
    recorded), state, action, anomaly, oob, episode_index, frame_index, in recording order, read
    through LeRobotDataset."""
    table, shape = _table(path)
    return _decode(path, table, shape, np.arange(table.num_rows))


def iter_episodes(path: Path):
    """(annotation, frames) of each episode of a dataset folder in turn, one episode decoded at a
    time (a dataset of any size streams in the memory of its longest episode)."""
    table, shape = _table(path)
    episode_of_row = np.asarray(table.column("episode_index").to_pylist(), np.int64)
    for annotation in read_episodes(path):
        rows = np.flatnonzero(episode_of_row == annotation["episode_index"])
        frames = _decode(path, table, shape, rows)
        if len(rows) != annotation.get("num_frames", len(rows)) or (np.diff(frames["frame_index"]) != 1).any():
            raise CorruptFile(f"{path}: episode {annotation['episode_index']}: expected {annotation.get('num_frames')} "
                             f"consecutive frames, found {len(rows)}")
        yield annotation, frames


def episode_commands(path: Path) -> dict[int, dict[str, np.ndarray]]:
    """Every episode's recorded `action` and `observation.state` (no image decoded), by episode index."""
    table, _ = _table(path)
    columns = {name: np.asarray(table.column(key).to_pylist(), np.float32).reshape(table.num_rows, -1)
               for name, key in (("action", "action"), ("state", "observation.state"))}
    episode_of_row = np.asarray(table.column("episode_index").to_pylist(), np.int64)
    return {int(i): {name: column[episode_of_row == i] for name, column in columns.items()} for i in np.unique(episode_of_row)}


def dataset_fingerprint(path: Path) -> str:
    """sha256 of a dataset's data files: the revision a model was trained on, for its card."""
    digest = hashlib.sha256()
    for file in sorted(Path(path).glob("data/**/*.parquet")):
        digest.update(file.relative_to(path).as_posix().encode())
        digest.update(file.read_bytes())
    return digest.hexdigest()
