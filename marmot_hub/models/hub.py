"""Shared base of every model: Hugging Face hub mixin, safetensors only, strict loading.

`load_model(path)` reads a model folder's config.json, picks the class from its `architecture`
and loads model.safetensors. No pickle is ever read: a folder offering only pickled weights is
refused before anything is deserialised.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from huggingface_hub import PyTorchModelHubMixin
from safetensors import SafetensorError
from safetensors.torch import load_file

from marmot_hub.errors import MarmotError, one_line, unknown

WEIGHTS = "model.safetensors"


def bf16_supported() -> bool:
    """CPUs with bfloat16 units (AMX, or AVX-512 BF16), as oneDNN sees them: training 2-3x faster under autocast."""
    return bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())

# Frames per forward pass. On CPU a batch of ~32 masks keeps the activations in cache: 3300
# images/s against 1650 at 512 (`marmot bench monitors`), so big offline batches are cut up.
INFERENCE_BATCH = 32


def in_batches(fn, frames: np.ndarray, size: int = INFERENCE_BATCH) -> np.ndarray:
    """fn over consecutive slices of at most `size` frames, results concatenated."""
    if len(frames) <= size:
        return fn(frames)
    return np.concatenate([fn(frames[i:i + size]) for i in range(0, len(frames), size)])


def check_frames(frames: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """uint8 RGB frames (N, *shape), or a clear ValueError."""
    frames = np.asarray(frames)
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[1:] != tuple(shape):
        raise ValueError(f"frames: expected uint8 array of shape (N, {', '.join(map(str, shape))}), got {frames.dtype} {frames.shape}")
    return frames


PICKLES = ("pytorch_model.bin", "model.pt", "model.pth", "model.pkl", "model.ckpt")
ARCHITECTURES: dict[str, type] = {}  # config.architecture -> modeling class, filled by the subclasses


class MarmotModel(torch.nn.Module, PyTorchModelHubMixin, library_name="marmot_hub", tags=["marmot", "runtime-monitoring"]):
    """A torch module saved and loaded the Hugging Face way (config.json + model.safetensors).

    A subclass names its dataclass `config_class`; the architecture name is that config's
    `architecture` field, written once there (as lerobot's policy factory finds a policy class
    from its config). `drives`: whether it maps frames to driving commands; `action_names` and
    `steering` say what its outputs are."""

    config_class: type | None = None
    preprocess_fields: tuple[str, ...] = ()  # the config fields `preprocess` depends on
    drives: bool = False
    action_names: tuple[str, ...] = ()
    steering: str | None = None
    # Frames per forward/backward pass in training and validation (None: the whole batch). The loss
    # must be a mean over independent frames, so a model with batch norm keeps None.
    batch_slice: int | None = None

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.config_class is not None:
            ARCHITECTURES[cls.config_class.architecture] = cls

    @property
    def architecture(self) -> str:
        return self.config.architecture

    @property
    def input_rows(self) -> tuple[int, int] | None:
        """The rows [top, bottom) of the camera frame `preprocess` reads, None for all of them: a
        follow-up frame need be transformed only there (`MetamorphicSuite`)."""
        return None

    @property
    def steering_index(self) -> int:
        """Column of the steering command in `predict`'s output."""
        return self.action_names.index(self.steering)

    def training_loss(self, inputs: torch.Tensor, targets: torch.Tensor | None) -> torch.Tensor:
        """The recipe's loss on a batch of preprocessed inputs (and their labels, for driving models)."""
        raise NotImplementedError(f"{type(self).__name__} has no training loss")

    @classmethod
    def _from_pretrained(cls, *, model_id: str, map_location: str = "cpu", strict: bool = True, **kwargs):
        """Local folders only, strict safetensors loading (the mixin's default also accepts pickles)."""
        for key in ("revision", "cache_dir", "force_download", "local_files_only", "token"):
            kwargs.pop(key, None)
        model = cls(**kwargs)
        file = Path(model_id) / WEIGHTS
        try:
            tensors = load_file(str(file), device=map_location)
            expected = model.state_dict()
            for name, tensor in tensors.items():  # load_state_dict would cast a wrong dtype silently
                want = expected.get(name)
                if want is not None and (tensor.dtype, tensor.shape) != (want.dtype, want.shape):
                    raise RuntimeError(f"tensor {name!r} is {tensor.dtype} {tuple(tensor.shape)}, "
                                       f"expected {want.dtype} {tuple(want.shape)}")
            model.load_state_dict(tensors, strict=strict)
        except (SafetensorError, RuntimeError, OSError) as exc:
            raise MarmotError(f"{file}: not loadable safetensors weights for {cls.config_class.architecture} ({one_line(exc)})") from None
        return model.eval()


def model_class(architecture: str, where: object = "model config") -> type[MarmotModel]:
    """The modeling class of an architecture name, or an error naming the known ones."""
    if architecture not in ARCHITECTURES:
        raise MarmotError(f"{where}: {unknown('architecture', architecture, sorted(ARCHITECTURES))}")
    return ARCHITECTURES[architecture]


def build_model(config) -> MarmotModel:
    """A freshly initialised model of a config (its class found from config.architecture)."""
    return model_class(config.architecture)(config)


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
    try:
        return model_class(architecture, where=config_file).from_pretrained(folder)
    except TypeError as exc:
        raise MarmotError(f"{config_file}: config does not fit {architecture} ({exc})") from None


@lru_cache(maxsize=1)
def _shared(folder: str, modified: int) -> MarmotModel:
    return load_model(folder)


def shared_model(path) -> MarmotModel:
    """The model in `path`, loaded once per process while the tasks that use it go on (one model in
    memory at a time; loaded again when its weights change)."""
    weights = Path(path) / WEIGHTS
    return _shared(str(path), weights.stat().st_mtime_ns if weights.is_file() else 0)
