"""Dave-2 (Bojarski et al. 2016) as in ThirdEye's code (tsigalko18/ase22 `utils_models.py`, `utils.py`):
five convolutions and four dense layers on the cropped, resized YUV frame; one output, the steering.

ThirdEye's Keras model normalises inside the network (x / 127.5 - 1); so does this one, so its
input is the uint8 YUV crop and the model owns all of its preprocessing.
"""

import cv2
import numpy as np
import torch
from torch import nn

from marmot_hub.models.dave2.configuration_dave2 import Dave2Config
from marmot_hub.models.dropout import IntegerMaskDropout
from marmot_hub.models.hub import MarmotModel, check_frames, in_batches

FRAME_SHAPE = (160, 320, 3)  # the Udacity simulator's camera frame
CONVOLUTIONS = ((24, 5, 2), (36, 5, 2), (48, 5, 2), (64, 3, 1), (64, 3, 1))  # channels, kernel, stride
DENSE = (100, 50, 10)
KERAS_HIDDEN = (1, 2, 3, 4, 5, 8, 9, 10)  # Keras layer index of each hidden conv / dense layer, in order
KERAS_DROPOUT = "6"  # Keras layer index of the dropout after the convolutions
REGULARISATION = 0.01  # Keras' default factor of l1, l2 and l1_l2 (what DeepCrime adds)


class _Elementwise(nn.Module):
    def __init__(self, fn):
        super().__init__()
        self.fn = fn

    def forward(self, x):
        return self.fn(x)


ACTIVATIONS = {  # Keras' activations (DeepCrime's ACH choices); softmax over the channels, as Keras' last axis
    # ELU in place: its backward then reads the output instead of taking exp of the input again
    # (a Dave-2 training step 3 % faster); no layer's backward needs the pre-activation values
    "elu": lambda: nn.ELU(inplace=True),
    "relu": nn.ReLU, "selu": nn.SELU, "sigmoid": nn.Sigmoid, "tanh": nn.Tanh, "softsign": nn.Softsign,
    "softmax": lambda: nn.Softmax(dim=1), "exponential": lambda: _Elementwise(torch.exp),
    "hard_sigmoid": lambda: _Elementwise(lambda x: torch.clamp(0.2 * x + 0.5, 0.0, 1.0)),
}
LOSSES = {"mse": lambda error: (error**2).mean(), "mae": lambda error: error.abs().mean()}


def _output_size(size: int) -> int:
    for _, kernel, stride in CONVOLUTIONS:
        size = (size - kernel) // stride + 1
    return size


class Dave2Net(MarmotModel):
    config_class = Dave2Config
    preprocess_fields = ("crop_top", "crop_bottom", "input_shape")
    drives = True
    action_names = ("steering",)  # Udacity's steering angle in [-1, 1], right positive
    steering = "steering"
    batch_slice = 64  # ThirdEye's batch of 128 in two halves: the same gradient, its activations nearer the cache

    def __init__(self, config: Dave2Config):
        super().__init__()
        for name in (config.activation, *config.layer_activation.values()):
            if name not in ACTIVATIONS:
                raise ValueError(f"Dave2Config: activation {name!r} is not one of {', '.join(ACTIVATIONS)}")
        if config.loss not in LOSSES or set(config.layer_regularisation.values()) - {"l1", "l2", "l1_l2"}:
            raise ValueError(f"Dave2Config: loss must be one of {', '.join(LOSSES)}, regularisation l1, l2 or l1_l2")
        if set(config.layer_dropout) - {KERAS_DROPOUT} or not all(0 <= p < 1 for p in config.layer_dropout.values()):
            raise ValueError(f"Dave2Config: layer_dropout maps layer {KERAS_DROPOUT} (the dropout after the convolutions) to a rate in [0, 1)")
        self.config = config
        every = config.dropout if config.mc_dropout else 0.0
        # DeepCrime's RCD changes this one layer; the MC-dropout variant keeps its own rate everywhere else
        after_convolutions = config.layer_dropout.get(KERAS_DROPOUT, config.dropout)
        hidden = iter(KERAS_HIDDEN)
        self.regularised = []  # (weights, kind) of the layers DeepCrime's RAW regularises

        def block(layer, dropout=every):
            index = str(next(hidden))
            if index in config.layer_regularisation:
                self.regularised.append((layer.weight, config.layer_regularisation[index]))
            act = ACTIVATIONS[config.layer_activation.get(index, config.activation)]()
            return [layer, act] + ([IntegerMaskDropout(dropout)] if dropout else [])

        layers, channels = [], 3
        conv_dropout = [every] * (len(CONVOLUTIONS) - 1) + [after_convolutions if every else 0.0]
        for (out, kernel, stride), dropout in zip(CONVOLUTIONS, conv_dropout):
            layers += block(nn.Conv2d(channels, out, kernel, stride), dropout)
            channels = out
        if not every:
            layers.append(nn.Dropout(after_convolutions))
        h, w = (_output_size(n) for n in config.input_shape)
        layers.append(nn.Flatten())
        width = channels * h * w
        for out in DENSE:
            layers += block(nn.Linear(width, out))
            width = out
        layers.append(nn.Linear(width, 1))
        self.layers = nn.Sequential(*layers)
        for layer in self.layers:  # Keras' defaults, which ThirdEye's models had: Glorot-uniform kernels, zero biases
            if isinstance(layer, (nn.Conv2d, nn.Linear)):
                nn.init.xavier_uniform_(layer.weight)
                nn.init.zeros_(layer.bias)
        self.to(memory_format=torch.channels_last)

    def preprocess(self, frames: np.ndarray) -> torch.Tensor:
        """RGB uint8 (N, 160, 320, 3) -> YUV uint8 (N, 3, 80, 160): crop sky and bonnet, resize (INTER_AREA)."""
        frames = check_frames(frames, FRAME_SHAPE)
        cfg = self.config
        size = tuple(cfg.input_shape)[::-1]

        def yuv(f):
            crop = np.ascontiguousarray(f[slice(*self.input_rows)])
            return cv2.cvtColor(cv2.resize(crop, size, interpolation=cv2.INTER_AREA), cv2.COLOR_RGB2YUV)

        images = np.stack([yuv(f) for f in frames]) if len(frames) else np.zeros((0, *cfg.input_shape, 3), np.uint8)
        return torch.from_numpy(images).permute(0, 3, 1, 2)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(N, 3, 80, 160) uint8 YUV -> (N, 1) steering."""
        x = (images.float() / 127.5 - 1.0).contiguous(memory_format=torch.channels_last)
        return self.layers(x)

    @torch.no_grad()
    def predict(self, frames: np.ndarray) -> np.ndarray:
        """Steering float32 (N, 1) for uint8 RGB frames, dropout off."""
        self.eval()
        return in_batches(lambda chunk: self(self.preprocess(chunk)).numpy(), check_frames(frames, FRAME_SHAPE))

    @property
    def input_rows(self) -> tuple[int, int]:
        """The rows of the camera frame the crop keeps."""
        return self.config.crop_top, FRAME_SHAPE[0] - self.config.crop_bottom

    @property
    def input_span(self) -> tuple[int, int]:
        """Rows and columns of the camera frame the input covers (augmentations scale by them)."""
        top, bottom = self.input_rows
        return bottom - top, FRAME_SHAPE[1]

    def training_loss(self, images, labels):
        """MSE (ThirdEye's recipe; MAE for DeepCrime's LCH), plus any regularisation RAW added.
        Training data with side cameras, (N, 3, ...) centre, left, right, is validated on the
        centre camera (training batches are augmented to one camera each)."""
        images = images[:, 0] if images.ndim == 5 else images
        loss = LOSSES[self.config.loss](self(images).float() - labels)
        for weights, kind in self.regularised:
            if "l1" in kind:
                loss = loss + REGULARISATION * weights.abs().sum()
            if "l2" in kind:
                loss = loss + REGULARISATION * (weights**2).sum()
        return loss
