"""Shared base of every model: Hugging Face hub mixin, safetensors only, strict loading.

`load_model(path)` reads a model folder's config.json, picks the class from its `architecture`
and loads model.safetensors. No pickle is ever read: a folder offering only pickled weights is
refused before anything is deserialised.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from huggingface_hub import PyTorchModelHubMixin
from safetensors import SafetensorError
from safetensors.torch import load_model as load_safetensors

from marmot_hub.errors import MarmotError, unknown

WEIGHTS = "model.safetensors"


def bf16_supported() -> bool:
    """CPUs with bfloat16 matrix units (AMX): training several times faster under autocast."""
    return bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())

# Frames per forward pass. On CPU a batch of ~32 masks keeps the activations in cache: 3300
# images/s against 1650 at 512 (`marmot bench monitors`), so big offline batches are cut up.
INFERENCE_BATCH = 32


def in_batches(fn, frames: np.ndarray, size: int = INFERENCE_BATCH) -> np.ndarray:
    """fn over consecutive slices of at most `size` frames, results concatenated."""
    if len(frames) <= size:
        return fn(frames)
    return np.concatenate([fn(frames[i:i + size]) for i in range(0, len(frames), size)])


PICKLES = ("pytorch_model.bin", "model.pt", "model.pth", "model.pkl", "model.ckpt")
ARCHITECTURES: dict[str, type] = {}


class MarmotModel(torch.nn.Module, PyTorchModelHubMixin, library_name="marmot_hub", tags=["marmot", "runtime-monitoring"]):
    """A torch module saved and loaded the Hugging Face way (config.json + model.safetensors)."""

    architecture: str = ""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.architecture:
            ARCHITECTURES[cls.architecture] = cls

    @classmethod
    def _from_pretrained(cls, *, model_id: str, map_location: str = "cpu", strict: bool = True, **kwargs):
        """Local folders only, strict safetensors loading (the mixin's default also accepts pickles)."""
        for key in ("revision", "cache_dir", "force_download", "local_files_only", "token"):
            kwargs.pop(key, None)
        model = cls(**kwargs)
        file = Path(model_id) / WEIGHTS
        try:
            load_safetensors(model, str(file), strict=strict, device=map_location)
        except (SafetensorError, RuntimeError, OSError) as exc:
            raise MarmotError(f"{file}: not loadable safetensors weights for {cls.architecture} ({' '.join(str(exc).split())[:200]})") from None
        return model.eval()


def load_model(path) -> MarmotModel:
    """Any model folder of a run (RUN/models/<name>), in eval mode."""
    folder = Path(path)
    config_file = folder / "config.json"
    if not folder.is_dir():
        raise MarmotError(f"{folder}: no such model folder")
    if not (folder / WEIGHTS).is_file():
        pickled = [name for name in PICKLES if (folder / name).exists()]
        if pickled:
            raise MarmotError(f"{folder / pickled[0]}: pickled weights are refused (never unpickled); expected {WEIGHTS}")
        raise MarmotError(f"{folder / WEIGHTS}: missing model weights")
    try:
        config = json.loads(config_file.read_text())
        architecture = config["architecture"]
    except FileNotFoundError:
        raise MarmotError(f"{config_file}: missing model config") from None
    except (ValueError, KeyError, TypeError):
        raise MarmotError(f"{config_file}: corrupt model config (expected JSON with an 'architecture' field)") from None
    if architecture not in ARCHITECTURES:
        raise MarmotError(f"{config_file}: {unknown('architecture', architecture, sorted(ARCHITECTURES))}")
    try:
        return ARCHITECTURES[architecture].from_pretrained(folder)
    except TypeError as exc:
        raise MarmotError(f"{config_file}: config does not fit {architecture} ({exc})") from None
