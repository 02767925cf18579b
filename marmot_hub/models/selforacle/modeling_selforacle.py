"""SelfOracle autoencoders on the YUV 80x160x3 frame; the score is the reconstruction error."""


import cv2
import numpy as np
import torch
from torch import nn

from marmot_hub.models.hub import INFERENCE_BATCH, MarmotModel, bf16_supported, in_batches
from marmot_hub.models.leorover.modeling_leorover import check_frames
from marmot_hub.models.selforacle.configuration_selforacle import SelfOracleConfig

INPUT = (3, 80, 160)
PIXELS = int(np.prod(INPUT))


def _dense(sizes: list[int]) -> list[nn.Module]:
    layers = []
    for a, b in zip(sizes, sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return layers


def _conv_block(a: int, b: int, resize: nn.Module) -> list[nn.Module]:
    return [nn.Conv2d(a, b, 3, padding=1), nn.BatchNorm2d(b), nn.ReLU(inplace=True), resize]


class SelfOracleAutoencoder(MarmotModel):
    architecture = "selforacle-autoencoder"

    def __init__(self, config: SelfOracleConfig):
        super().__init__()
        self.config = config
        kind = config.kind
        if kind == "SAE":
            self.encoder, self.decoder = nn.Sequential(nn.Flatten(), *_dense([PIXELS, 64])), nn.Linear(64, PIXELS)
        elif kind == "DAE":
            self.encoder = nn.Sequential(nn.Flatten(), *_dense([PIXELS, 256, 128, 64]))
            self.decoder = nn.Sequential(*_dense([64, 128, 256]), nn.Linear(256, PIXELS))
        elif kind == "CAE":
            self.encoder = nn.Sequential(*_conv_block(3, 64, nn.MaxPool2d(2)), *_conv_block(64, 32, nn.MaxPool2d(2)),
                                         *_conv_block(32, 16, nn.MaxPool2d(2)))
            self.decoder = nn.Sequential(*_conv_block(16, 16, nn.Upsample(scale_factor=2)), *_conv_block(16, 32, nn.Upsample(scale_factor=2)),
                                         *_conv_block(32, 64, nn.Upsample(scale_factor=2)), nn.Conv2d(64, 3, 3, padding=1))
            self.to(memory_format=torch.channels_last)  # several times faster convolutions on CPU
        else:  # VAE: encoder gives mean and log-variance of a 2-d latent
            self.encoder = nn.Sequential(nn.Flatten(), *_dense([PIXELS, 512]), nn.Linear(512, 2 * config.latent))
            self.decoder = nn.Sequential(*_dense([config.latent, 512]), nn.Linear(512, PIXELS))

    def preprocess(self, frames: np.ndarray) -> torch.Tensor:
        """RGB uint8 (N, 120, 160, 3) -> cropped YUV uint8 (N, 3, 80, 160)."""
        frames = check_frames(frames)[:, self.config.crop_top:]
        yuv = np.stack([cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2YUV) for f in frames])
        return torch.from_numpy(yuv).permute(0, 3, 1, 2).contiguous()

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """uint8 YUV (N, 3, 80, 160) -> reconstruction in [0, 1] (N, 3, 80, 160), and the VAE's KL term."""
        x = images.float() / 255
        if self.config.kind == "CAE":
            x = x.contiguous(memory_format=torch.channels_last)
        code = self.encoder(x)
        kl = None
        if self.config.kind == "VAE":
            mean, log_var = code.chunk(2, dim=1)
            code = mean + torch.randn_like(mean) * torch.exp(0.5 * log_var) if self.training else mean
            kl = -0.5 * torch.mean(torch.sum(1 + log_var - mean**2 - log_var.exp(), dim=1))
        return torch.sigmoid(self.decoder(code)).reshape(-1, *INPUT), kl

    def reconstruction_error(self, images: torch.Tensor) -> torch.Tensor:
        """Per-image mean squared error (N,) of the reconstruction."""
        recon, _ = self(images)
        return ((recon.float() - images.float() / 255) ** 2).flatten(1).mean(1)

    @torch.no_grad()
    def predict(self, frames: np.ndarray) -> np.ndarray:
        """Per-image reconstruction error float32 (N,) of uint8 RGB frames."""
        self.eval()
        convolutional = self.config.kind == "CAE"  # full-resolution convolutions: 3x faster in bf16, errors within 3e-4
        with torch.autocast("cpu", torch.bfloat16, enabled=convolutional and bf16_supported()):
            return in_batches(lambda chunk: self.reconstruction_error(self.preprocess(chunk)).float().numpy(),
                              check_frames(frames), 8 if convolutional else INFERENCE_BATCH)
