"""One training loop for every model: seeded split, Adam, early stopping, LR reduction on plateau.

Inputs stay uint8 tensors and are converted per batch. On CPUs with bfloat16 units
(AMX, or AVX-512 BF16) training and validation run under bf16 autocast, 2-3x faster than fp32.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from tqdm import tqdm

from marmot_hub.models.hub import bf16_supported


@dataclass
class FitConfig:
    epochs: int = 30
    batch_size: int = 64
    lr: float = 1e-3
    val_fraction: float = 0.2
    patience: int = 5  # epochs without a better validation loss before stopping
    plateau_patience: int = 2  # epochs without improvement before the LR is reduced
    plateau_factor: float = 0.5
    bf16: bool = True  # autocast on CPUs that support it
    max_samples: int = 0  # train and validate on a seeded random subset of this size (0: all)


@dataclass
class FitResult:
    val_loss: float
    epochs: int
    images_per_second: float
    seconds: float


def fit(model: torch.nn.Module, loss_fn: Callable, inputs: torch.Tensor, targets: torch.Tensor | None, cfg: FitConfig,
        seed: int, desc: str, augment: Callable | None = None) -> FitResult:
    """Train in place and keep the weights of the best validation epoch.

    loss_fn(model, x, y) -> scalar, a mean over the batch; augment(x, y, rng) -> (x, y) is applied
    to training batches only. A model with a `batch_slice` is run that many frames at a time and
    the slices' losses, weighted by their share of the batch, give the batch's gradient.
    """
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    order = rng.permutation(len(inputs))
    if cfg.max_samples:
        order = order[: cfg.max_samples]
    n_val = max(1, int(round(cfg.val_fraction * len(order))))
    val_idx, train_idx = order[:n_val], order[n_val:]
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    plateau = torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer, factor=cfg.plateau_factor, patience=cfg.plateau_patience)
    autocast = cfg.bf16 and bf16_supported()
    batch_slice = getattr(model, "batch_slice", None)  # a plain torch module has none
    slice_size, validation_batch = batch_slice or cfg.batch_size, batch_slice or cfg.batch_size * 4
    best, best_state, stale, seen, start = float("inf"), None, 0, 0, time.perf_counter()
    bar = tqdm(range(cfg.epochs), desc=desc, unit="epoch", leave=False)
    epoch = 0
    for epoch in bar:
        model.train()
        for batch in np.array_split(rng.permutation(train_idx), max(1, len(train_idx) // cfg.batch_size)):
            x, y = inputs[batch], None if targets is None else targets[batch]
            if augment is not None:
                x, y = augment(x, y, rng)
            optimizer.zero_grad(set_to_none=True)
            backward(model, loss_fn, x, y, slice_size, autocast)
            optimizer.step()
            seen += len(batch)
        val = evaluate(model, loss_fn, inputs, targets, val_idx, validation_batch, autocast)
        plateau.step(val)
        bar.set_postfix(val_loss=f"{val:.5f}")
        if val < best - 1e-7:
            best, best_state, stale = val, copy.deepcopy(model.state_dict()), 0
        else:
            stale += 1
            if stale >= cfg.patience:
                break
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    seconds = time.perf_counter() - start
    return FitResult(float(best), epoch + 1, seen / seconds, seconds)


def backward(model, loss_fn, x, y, slice_size: int, autocast: bool) -> None:
    """Accumulate the gradient of the batch's mean loss, computed `slice_size` frames at a time:
    each slice's mean loss weighted by its share of the batch."""
    parts = max(1, len(x) // slice_size)
    for xs, ys in zip(x.tensor_split(parts), [None] * parts if y is None else y.tensor_split(parts)):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
            loss = loss_fn(model, xs, ys) * (len(xs) / len(x))
        loss.backward()


@torch.no_grad()
def evaluate(model, loss_fn, inputs, targets, idx, batch_size, autocast: bool) -> float:
    """Mean loss over idx in eval mode."""
    model.eval()
    total = 0.0
    for batch in np.array_split(idx, max(1, int(np.ceil(len(idx) / batch_size)))):
        y = None if targets is None else targets[batch]
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
            total += float(loss_fn(model, inputs[batch], y)) * len(batch)
    return total / len(idx)
