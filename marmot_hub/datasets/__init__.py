"""Recorded driving episodes as LeRobot v3 datasets (SPEC §6)."""
from marmot_hub.datasets.annotation import EpisodeAnnotation, oob_transitions
from marmot_hub.datasets.reading import dataset_fingerprint, episode_commands, iter_episodes, read_frames
from marmot_hub.datasets.recording import ANNOTATIONS, EpisodeWriter, check_dataset, completed_episodes, load_dataset, read_episodes

__all__ = ["ANNOTATIONS", "EpisodeAnnotation", "EpisodeWriter", "check_dataset", "completed_episodes", "dataset_fingerprint",
           "episode_commands", "iter_episodes", "load_dataset", "oob_transitions", "read_episodes", "read_frames"]
