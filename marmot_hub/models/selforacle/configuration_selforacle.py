"""Configuration of SelfOracle's autoencoders (Stocco et al. 2020; paper §4.5, SPEC §11)."""

from dataclasses import dataclass

KINDS = ("SAE", "DAE", "CAE", "VAE")


@dataclass
class SelfOracleConfig:
    architecture: str = "selforacle-autoencoder"
    kind: str = "SAE"  # SAE: one hidden layer of 64; DAE: 256-128-64-128-256; CAE: conv 64-32-16; VAE: 512, latent 2
    crop_top: int = 40  # rows removed from the top of the 120x160 frame: an 80x160 input
    latent: int = 2  # VAE only

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"SelfOracleConfig.kind: unknown autoencoder {self.kind!r}; valid: {', '.join(KINDS)}")
