"""Training augmentations: SelfOracle's (flip, translate, shadow, brightness, on 60% of samples)
and ThirdEye's for Dave-2 (a random camera of three with its steering correction, then flip,
translation, shadow and brightness, each adjusting the label as ThirdEye's `utils.augment` does)."""

from __future__ import annotations

import functools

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
    yy, xx = _pixel_grid(h, w)
    shadow = (xx - x1) * h - (x2 - x1) * yy > 0
    if rng.random() < 0.5:
        shadow = ~shadow
    hsv[..., 2][shadow] *= rng.uniform(0.5, 0.9)
    hsv[..., 2] *= rng.uniform(0.75, 1.25)
    return cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2RGB)


def selforacle_augment(fraction: float, colour: str = "yuv"):
    """augment(x, y, rng) for the trainer: x is a batch of inputs uint8 (B, 3, H, W) in `colour`."""

    def augment(images: torch.Tensor, labels, rng: np.random.Generator):
        out = images.clone()
        for i in np.flatnonzero(rng.random(len(images)) < fraction):
            rgb = cv2.merge(list(images[i].numpy()))
            rgb = cv2.cvtColor(rgb, cv2.COLOR_YUV2RGB) if colour == "yuv" else rgb
            rgb = augment_frame(rgb, rng)
            out[i] = torch.from_numpy(cv2.cvtColor(rgb, cv2.COLOR_RGB2YUV) if colour == "yuv" else rgb).permute(2, 0, 1)
        return out, labels

    return augment


SIDE_CAMERA_STEERING = (0.0, 0.2, -0.2)  # centre, left, right: the left camera sees the car as if it drifted left


def driving_augment(fraction: float, steering: int, frame_shape: tuple[int, int], crop_rows: int):
    """ThirdEye's Dave-2 augmentation on `fraction` of each batch, applied to the model's YUV input.

    x is (B, 3 cameras, 3, h, w) (centre, left, right) or (B, 3, h, w) without side cameras;
    the result is one camera per sample. Flip, crop-resize and YUV commute, so ThirdEye's pixel
    ranges on the 160x320 frame (translation x +-50, y +-5 px, steering 0.002 per px) are scaled
    to the input (frame width / w, cropped rows / h)."""
    sx, sy = frame_shape[1], crop_rows  # raw pixels spanned by the input's width and height

    def augment(images: torch.Tensor, labels: torch.Tensor, rng: np.random.Generator):
        cameras = images if images.ndim == 5 else images[:, None]
        out, labels = cameras[:, 0].clone(), labels.clone()
        h, w = out.shape[2:]
        for i in np.flatnonzero(rng.random(len(out)) < fraction):
            camera = int(rng.integers(cameras.shape[1])) if cameras.shape[1] > 1 else 0
            y = float(labels[i, steering]) + SIDE_CAMERA_STEERING[camera]
            image = cv2.merge(list(cameras[i, camera].numpy()))  # channel planes to pixels, 7x faster than a strided copy
            if rng.random() < 0.5:
                image, y = cv2.flip(image, 1), -y
            tx, ty = 100 * (rng.random() - 0.5), 10 * (rng.random() - 0.5)
            y += 0.002 * tx
            move = np.float32([[1, 0, tx * w / sx], [0, 1, ty * h / sy]])
            image = cv2.warpAffine(image, move, (w, h), borderValue=(0, 128, 128))  # black, as ThirdEye's zeros
            rgb = cv2.cvtColor(image, cv2.COLOR_YUV2RGB)
            rgb = _random_shadow(rgb, rng)
            hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
            hsv[..., 2] = np.clip(hsv[..., 2] * (1.0 + 0.4 * (rng.random() - 0.5)), 0, 255)
            out[i] = torch.from_numpy(cv2.cvtColor(cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB), cv2.COLOR_RGB2YUV)).permute(2, 0, 1)
            labels[i, steering] = y
        return out, labels

    return augment


@functools.cache
def _pixel_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column index of every pixel (read-only, made once per image size)."""
    grid = np.mgrid[0:h, 0:w]
    grid.flags.writeable = False
    return grid[0], grid[1]


def _random_shadow(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One side of a random line from the top edge to the bottom edge, lightness x U(0.2, 0.5)."""
    h, w = rgb.shape[:2]
    x1, x2 = w * rng.random(), w * rng.random()
    ym, xm = _pixel_grid(h, w)
    side = ((ym - 0) * (x2 - x1) - (h - 0) * (xm - x1) > 0) == bool(rng.integers(2))
    hls = cv2.cvtColor(rgb, cv2.COLOR_RGB2HLS)
    hls[..., 1][side] = (hls[..., 1][side] * rng.uniform(0.2, 0.5)).astype(np.uint8)
    return cv2.cvtColor(hls, cv2.COLOR_HLS2RGB)
