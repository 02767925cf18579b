"""Configuration of SelfOracle's autoencoders (Stocco et al. 2020; paper §4.5, SPEC §11).

The input geometry is the case study's: the camera frame's (H, W), rows cropped from its top,
and the (H, W) the crop is resized to (no resize where they agree)."""

from dataclasses import dataclass


@dataclass
class SelfOracleConfig:
    frame_shape: list[int]  # camera frame (H, W)
    input_shape: list[int]  # autoencoder input (H, W) after crop and resize
    crop_top: int = 0  # rows removed from the top of the frame
    colour: str = "yuv"  # what the autoencoder sees: "yuv" (the paper's LeoRover) or "rgb" (ThirdEye's Udacity)
    architecture: str = "selforacle-autoencoder"
    kind: str = "SAE"  # a registered kind (modeling_selforacle.AUTOENCODERS): SAE, DAE, CAE, VAE
    latent: int = 2  # VAE only
