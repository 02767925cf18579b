"""Recorded driving episodes as LeRobot v3 datasets (SPEC §6)."""
from marmot_hub.datasets.recording import (
    ANNOTATIONS,
    FPS,
    IMAGE_SHAPE,
    EpisodeWriter,
    completed_episodes,
    episode_features,
    load_dataset,
    read_episodes,
)
from marmot_hub.datasets.reading import dataset_fingerprint, iter_episodes, read_frames

__all__ = ["ANNOTATIONS", "FPS", "IMAGE_SHAPE", "EpisodeWriter", "completed_episodes", "episode_features",
           "load_dataset", "read_episodes", "read_frames", "iter_episodes", "dataset_fingerprint"]
