"""LeoRoverNet: five convolutions and two dense layers on the HSV tape mask, heads linear/angular.

The model owns its preprocessing (RGB frame -> tape mask), so monitors and the simulator only
ever hand it uint8 RGB frames, exactly what the rover's camera gives.
"""


import cv2
import numpy as np
import torch
from torch import nn

from marmot_hub.models.dropout import IntegerMaskDropout
from marmot_hub.models.hub import MarmotModel, check_frames, in_batches
from marmot_hub.models.leorover.configuration_leorover import LeoRoverConfig

FRAME_SHAPE = (120, 160, 3)  # the rover's camera frame
LOSS_WEIGHTS = (0.3, 0.7)  # linear, angular (paper)


class LeoRoverNet(MarmotModel):
    config_class = LeoRoverConfig
    preprocess_fields = ("hsv_low", "hsv_high")
    drives = True
    action_names = ("linear", "angular")  # m/s, rad/s
    steering = "angular"

    def __init__(self, config: LeoRoverConfig):
        super().__init__()
        self.config = config
        conv_drop = config.dropout if config.mc_dropout else 0.0
        layers, channels = [], 1
        for out, kernel, stride in ((24, 5, 2), (32, 5, 2), (64, 5, 2), (64, 3, 2), (64, 3, 1)):
            layers += [nn.Conv2d(channels, out, kernel, stride), nn.ReLU(inplace=True)]  # in place: no fresh MBs per batch
            if conv_drop:
                layers.append(IntegerMaskDropout(conv_drop))
            channels = out
        self.features = nn.Sequential(*layers, nn.Flatten())
        # dense 100 and 50 are linear, as in the reference model (jonayerdi/marmot utils/sut.py,
        # leorover_scripts/LeoRover_MutantTraining.py: Dense(units=100, activation='linear'))
        self.dense = nn.Sequential(nn.Linear(64 * 3 * 6, 100), nn.Dropout(config.dropout),
                                   nn.Linear(100, 50), nn.Dropout(config.dropout))
        self.linear_head = nn.Linear(50, 1)
        self.angular_head = nn.Linear(50, 1)
        self.to(memory_format=torch.channels_last)

    def preprocess(self, frames: np.ndarray) -> torch.Tensor:
        """RGB uint8 (N, 120, 160, 3) -> tape mask uint8 (N, 1, 120, 160) in {0, 1}."""
        frames = check_frames(frames, FRAME_SHAPE)
        low, high = tuple(self.config.hsv_low), tuple(self.config.hsv_high)

        def tape(chunk):  # a chunk as one tall image: one OpenCV call each, a bounded HSV copy
            return cv2.inRange(cv2.cvtColor(chunk.reshape(-1, *FRAME_SHAPE[1:]), cv2.COLOR_RGB2HSV), low, high)

        masks = in_batches(tape, frames, size=256) >> 7 if len(frames) else np.zeros(0, np.uint8)
        return torch.from_numpy(masks.reshape(len(frames), 1, *FRAME_SHAPE[:2]))

    def forward(self, masks: torch.Tensor) -> torch.Tensor:
        """(N, 1, 120, 160) mask in [0, 1] -> (N, 2) (linear, angular)."""
        x = masks.float().contiguous(memory_format=torch.channels_last)
        h = self.dense(self.features(x))
        return torch.cat([self.linear_head(h), self.angular_head(h)], 1)

    @torch.no_grad()
    def predict(self, frames: np.ndarray) -> np.ndarray:
        """(linear, angular) float32 (N, 2) for uint8 RGB frames, dropout off."""
        self.eval()
        return in_batches(lambda chunk: self(self.preprocess(chunk)).numpy(), check_frames(frames, FRAME_SHAPE))

    def training_loss(self, masks, labels):
        """MSE weighted 0.3 linear / 0.7 angular (paper §4.1)."""
        error = (self(masks).float() - labels) ** 2
        return LOSS_WEIGHTS[0] * error[:, 0].mean() + LOSS_WEIGHTS[1] * error[:, 1].mean()
