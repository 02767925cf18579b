"""SelfOracle's training augmentation: flip, translate, shadow, brightness, on 60% of samples."""

from __future__ import annotations

import cv2
import numpy as np
import torch


def augment_frame(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One randomly augmented copy of an RGB frame (uint8, H x W x 3)."""
    h, w = rgb.shape[:2]
    out = rgb[:, ::-1] if rng.random() < 0.5 else rgb
    dx, dy = rng.uniform(-0.1, 0.1) * w, rng.uniform(-0.05, 0.05) * h
    out = cv2.warpAffine(np.ascontiguousarray(out), np.float32([[1, 0, dx], [0, 1, dy]]), (w, h), borderMode=cv2.BORDER_REPLICATE)
    hsv = cv2.cvtColor(out, cv2.COLOR_RGB2HSV).astype(np.float32)
    x1, x2 = rng.uniform(0, w, 2)  # a shadow: the half-plane on one side of a random line
    yy, xx = np.mgrid[0:h, 0:w]
    shadow = (xx - x1) * h - (x2 - x1) * yy > 0
    if rng.random() < 0.5:
        shadow = ~shadow
    hsv[..., 2][shadow] *= rng.uniform(0.5, 0.9)
    hsv[..., 2] *= rng.uniform(0.75, 1.25)
    return cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2RGB)


def selforacle_augment(fraction: float):
    """augment(x, rng) for the trainer: x is a batch of YUV inputs uint8 (B, 3, H, W)."""

    def augment(yuv: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
        out = yuv.clone()
        for i in np.flatnonzero(rng.random(len(yuv)) < fraction):
            rgb = cv2.cvtColor(np.ascontiguousarray(yuv[i].permute(1, 2, 0).numpy()), cv2.COLOR_YUV2RGB)
            out[i] = torch.from_numpy(cv2.cvtColor(augment_frame(rgb, rng), cv2.COLOR_RGB2YUV)).permute(2, 0, 1)
        return out

    return augment
