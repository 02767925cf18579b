"""SelfOracle autoencoders on the camera frame (YUV, or RGB as ThirdEye has it); the score is the
reconstruction error. The layers are the reference's (jonayerdi/marmot and testingautomated-usi/
selforacle `selforacle/.../autoencoders/*.py`), trained on the reconstruction MSE alone as there.

Kinds are registered builders (`@autoencoder`), so a new kind is one entry, not a new branch."""


from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np
import torch
from torch import nn

from marmot_hub.errors import unknown
from marmot_hub.models.hub import INFERENCE_BATCH, MarmotModel, bf16_supported, check_frames, in_batches
from marmot_hub.models.selforacle.configuration_selforacle import SelfOracleConfig


@dataclass(frozen=True)
class AutoencoderKind:
    """build(config, pixels) -> (encoder, decoder). A variational encoder outputs mean and
    log-variance; a convolutional one runs channels-last (several times faster on CPU) and
    predicts in bf16 where the CPU has bf16 units (3x faster, errors within 3e-4)."""

    build: Callable[[SelfOracleConfig, int], tuple[nn.Module, nn.Module]]
    convolutional: bool = False
    variational: bool = False


AUTOENCODERS: dict[str, AutoencoderKind] = {}


def autoencoder(name: str, **flags):
    def wrap(build):
        AUTOENCODERS[name] = AutoencoderKind(build, **flags)
        return build

    return wrap


def _dense(sizes: list[int]) -> list[nn.Module]:
    layers = []
    for a, b in zip(sizes, sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return layers


def _conv_block(a: int, b: int, resize: nn.Module) -> list[nn.Module]:
    return [nn.Conv2d(a, b, 3, padding=1), nn.BatchNorm2d(b), nn.ReLU(inplace=True), resize]


# Which rows (or columns) of a 3x3 kernel on a map reach each output row of the kernel applied
# to that map up-sampled 2x (nearest): an even output row sees input rows (-1, 0) through taps
# (0, 1+2), an odd one rows (0, 1) through taps (0+1, 2). Indexed [phase, new tap, old tap].
_PHASE_TAPS = torch.tensor([[[1., 0, 0], [0, 1, 1], [0, 0, 0]],
                            [[0., 0, 0], [1, 1, 0], [0, 0, 1]]])


def upsampled_conv(x: torch.Tensor, conv: nn.Conv2d) -> torch.Tensor:
    """conv(nearest 2x up-sampling of x) computed on x itself: one 3x3 convolution with a kernel
    per output phase (4x the channels, the taps that meet the same input pixel summed), then a
    pixel shuffle. The same function of the same weights, to float rounding; where the
    convolution has few output channels (the CAE's 3-channel reconstruction) it runs 2.3-2.5x
    faster on CPU, training and predicting, than on the 4x larger map."""
    taps = _PHASE_TAPS.to(conv.weight)
    kernel = torch.einsum("ark,bsl,ockl->oabcrs", taps, taps, conv.weight).flatten(0, 2)
    return nn.functional.pixel_shuffle(nn.functional.conv2d(x, kernel, conv.bias.repeat_interleave(4), padding=1), 2)


class _UpsampledOutput(nn.Sequential):
    """A decoder whose last layers are a nearest 2x up-sampling, a 3x3 convolution and a batch norm,
    the first two run as `upsampled_conv`; its layers and weights are those of the plain nn.Sequential."""

    def __init__(self, *layers: nn.Module):
        super().__init__(*layers)
        *_, upsample, conv, norm = layers
        if not (isinstance(upsample, nn.Upsample) and upsample.scale_factor == 2 and upsample.mode == "nearest"
                and isinstance(conv, nn.Conv2d) and conv.kernel_size == (3, 3) and conv.stride == (1, 1)
                and conv.padding == (1, 1) and conv.groups == 1 and conv.dilation == (1, 1)
                and isinstance(norm, nn.BatchNorm2d)):
            raise ValueError("_UpsampledOutput: the last layers must be Upsample(scale_factor=2), a 3x3 Conv2d, padding 1, "
                             "and a BatchNorm2d")

    def forward(self, x):
        *layers, _, conv, norm = self
        for layer in layers:
            x = layer(x)
        return norm(upsampled_conv(x, conv))


@autoencoder("SAE")
def sae(config, pixels):
    """One hidden layer of 64."""
    return nn.Sequential(nn.Flatten(), *_dense([pixels, 64])), nn.Linear(64, pixels)


@autoencoder("DAE")
def dae(config, pixels):
    """Dense 256-128-64-128-256, the bottleneck of 64 sigmoid (the others ReLU)."""
    return (nn.Sequential(nn.Flatten(), *_dense([pixels, 256, 128]), nn.Linear(128, 64), nn.Sigmoid()),
            nn.Sequential(*_dense([64, 128, 256]), nn.Linear(256, pixels)))


@autoencoder("CAE", convolutional=True)
def cae(config, pixels):
    """Convolutions 64-32-16 with batch norm, max-pool / up-sample, and the 3-channel output
    convolution with a batch norm too. The last up-sampling and convolution run as one
    (`upsampled_conv`); the earlier pairs, with 32 and 64 output channels, run faster as they are
    (by 5-23 %)."""
    encoder = nn.Sequential(*_conv_block(3, 64, nn.MaxPool2d(2)), *_conv_block(64, 32, nn.MaxPool2d(2)),
                            *_conv_block(32, 16, nn.MaxPool2d(2)))
    decoder = _UpsampledOutput(*_conv_block(16, 16, nn.Upsample(scale_factor=2)), *_conv_block(16, 32, nn.Upsample(scale_factor=2)),
                               *_conv_block(32, 64, nn.Upsample(scale_factor=2)), nn.Conv2d(64, 3, 3, padding=1),
                               nn.BatchNorm2d(3))
    return encoder, decoder


@autoencoder("VAE", variational=True)
def vae(config, pixels):
    """Hidden 512, a latent of `config.latent` (mean and log-variance): the decoder gets a sampled
    latent in training and scoring alike, and no KL term is trained, as in both references (their
    VAE is compiled with loss='mean_squared_error')."""
    return (nn.Sequential(nn.Flatten(), *_dense([pixels, 512]), nn.Linear(512, 2 * config.latent)),
            nn.Sequential(*_dense([config.latent, 512]), nn.Linear(512, pixels)))


class SelfOracleAutoencoder(MarmotModel):
    config_class = SelfOracleConfig
    preprocess_fields = ("frame_shape", "input_shape", "crop_top", "colour")

    def __init__(self, config: SelfOracleConfig):
        super().__init__()
        if config.kind not in AUTOENCODERS:
            raise ValueError(f"SelfOracleConfig.kind: {unknown('autoencoder', config.kind, AUTOENCODERS)}")
        if config.colour not in ("yuv", "rgb"):
            raise ValueError(f"SelfOracleConfig.colour: expected 'yuv' or 'rgb', got {config.colour!r}")
        self.config, self.kind = config, AUTOENCODERS[config.kind]
        self.input = (3, *config.input_shape)
        self.encoder, self.decoder = self.kind.build(config, int(np.prod(self.input)))
        if self.kind.convolutional:
            self.to(memory_format=torch.channels_last)

    def preprocess(self, frames: np.ndarray) -> torch.Tensor:
        """RGB uint8 (N, H, W, 3) -> cropped (and resized) YUV or RGB uint8 (N, 3, h, w)."""
        frames = check_frames(frames, (*self.config.frame_shape, 3))[:, self.config.crop_top:]
        size, yuv = tuple(self.config.input_shape), self.config.colour == "yuv"

        def image(f):
            f = np.ascontiguousarray(f)
            if f.shape[:2] != size:
                f = cv2.resize(f, size[::-1], interpolation=cv2.INTER_AREA)
            return cv2.cvtColor(f, cv2.COLOR_RGB2YUV) if yuv else f

        return torch.from_numpy(np.stack([image(f) for f in frames])).permute(0, 3, 1, 2).contiguous()

    def forward(self, images: torch.Tensor, noise: torch.Tensor | None = None) -> torch.Tensor:
        """uint8 image (N, 3, h, w) -> reconstruction in [0, 1] (N, 3, h, w). A VAE decodes
        mean + noise * std of its latent; `noise` (N, latent) standard normal, drawn here if not given."""
        x = images.float() / 255
        if self.kind.convolutional:
            x = x.contiguous(memory_format=torch.channels_last)
        code = self.encoder(x)
        if self.kind.variational:
            mean, log_var = code.chunk(2, dim=1)
            code = mean + (torch.randn_like(mean) if noise is None else noise) * torch.exp(0.5 * log_var)
        return torch.sigmoid(self.decoder(code)).reshape(-1, *self.input)

    def reconstruction_error(self, images: torch.Tensor, noise: torch.Tensor | None = None) -> torch.Tensor:
        """Per-image mean squared error (N,) of the reconstruction."""
        return ((self(images, noise).float() - images.float() / 255) ** 2).flatten(1).mean(1)

    def training_loss(self, images, _):
        """Reconstruction MSE."""
        return ((self(images).float() - images.float() / 255) ** 2).mean()

    @torch.no_grad()
    def predict(self, frames: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Per-image reconstruction error float32 (N,) of uint8 RGB frames. A VAE's latent noise
        comes from `rng`, one draw per frame in order (default: a generator seeded 0), so
        scoring frame by frame or in batches gives the same errors."""
        self.eval()
        convolutional, frames, noise = self.kind.convolutional, np.asarray(frames), None
        if self.kind.variational:
            rng = np.random.default_rng(0) if rng is None else rng
            noise = torch.from_numpy(rng.standard_normal((len(frames), self.config.latent), dtype=np.float32))

        def errors(index: np.ndarray) -> np.ndarray:  # one batch's frame indices
            return self.reconstruction_error(self.preprocess(frames[index]), None if noise is None else noise[index]).float().numpy()

        with torch.autocast("cpu", torch.bfloat16, enabled=convolutional and bf16_supported()):
            return in_batches(errors, np.arange(len(frames)), 8 if convolutional else INFERENCE_BATCH)
