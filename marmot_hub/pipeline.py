"""`marmot benchmark`: every stage in order, each cached by a marker written when it completes."""

from __future__ import annotations

import time
from pathlib import Path

from marmot_hub.files import write_json_atomic
from marmot_hub.record import load_preset, record_training
from marmot_hub.training.zoo import train_zoo

STAGES_DIR = ".stages"


def _done(out: Path, stage: str) -> bool:
    return (out / STAGES_DIR / f"{stage}.json").is_file()


def _mark(out: Path, stage: str, info: dict) -> None:
    """Atomically note that a stage finished (what it produced, how long it took)."""
    (out / STAGES_DIR).mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / STAGES_DIR / f"{stage}.json", info)


def run_benchmark(preset_name: str, out: Path, seed: int = 0) -> dict:
    """Run the stages that are not done yet; a stage cut off halfway resumes where it stopped."""
    preset = load_preset(preset_name)
    stages = {
        "record": lambda: {"datasets": [str(p) for p in record_training(preset, out, seed, resume=True)]},
        "train": lambda: {"models": len(train_zoo(preset_name, out))},
    }
    summary = {}
    for stage, run in stages.items():
        if _done(out, stage):
            summary[stage] = "cached"
            continue
        start = time.perf_counter()
        info = run()
        info["seconds"] = round(time.perf_counter() - start, 1)
        _mark(out, stage, info)
        summary[stage] = f"{info['seconds']} s"
    for stage, state in summary.items():
        print(f"{stage:>10}: {state}")
    print("later stages (evaluation recordings, score, evaluate) are not part of this version yet")
    return summary
