"""Configuration of the LeoRover line-follower network (paper §4.1, SPEC §11)."""

from dataclasses import dataclass, field


@dataclass
class LeoRoverConfig:
    architecture: str = "leorover-net"
    hsv_low: list[int] = field(default_factory=lambda: [2, 0, 36])  # OpenCV HSV range of the tape
    hsv_high: list[int] = field(default_factory=lambda: [35, 255, 255])
    dropout: float = 0.1  # after each dense layer
    mc_dropout: bool = False  # dropout between all layers, sampled at inference by MC Dropout
    mc_passes: int = 16  # the stochastic passes MC Dropout samples (paper: 16)
