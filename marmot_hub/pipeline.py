"""`marmot benchmark`: every stage in order, each cached by a marker written when it completes.

record -> train -> calibrate (anomaly intensities at the model's frontier) -> mutate (mutant
search) -> evalrecord (closed-loop evaluation recordings) -> score -> evaluate. A stage's
outputs are complete before its marker is written; a stage cut off halfway resumes (recordings,
models, per-dataset scores) or is redone (evaluation) on the next run."""

from __future__ import annotations

import json
import time
from pathlib import Path

from marmot_hub import faults
from marmot_hub.evaluation import evaluate_run, score_run
from marmot_hub.evaluation.protocol import check_protocol
from marmot_hub.executor import SERIAL, Executor
from marmot_hub.files import RUN_LOCK, locked, write_json_atomic
from marmot_hub.frontier.calibration import calibrate_anomalies
from marmot_hub.frontier.mutants import search_mutants
from marmot_hub.record import load_preset, record_evaluation, record_training
from marmot_hub.training.zoo import train_zoo

STAGES_DIR = ".stages"


def _done(out: Path, stage: str) -> bool:
    return (out / STAGES_DIR / f"{stage}.json").is_file()


def _mark(out: Path, stage: str, info: dict) -> None:
    """Atomically note that a stage finished (what it produced, how long it took)."""
    (out / STAGES_DIR).mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / STAGES_DIR / f"{stage}.json", info)


def run_benchmark(preset_name: str, out: Path, case, seed: int = 0, executor: Executor = SERIAL) -> dict:
    """Run the stages of a case study's benchmark that are not done yet, each stage's tasks through
    the executor; a stage cut off halfway resumes where it stopped."""
    check_protocol(case)
    preset = load_preset(preset_name, case)
    with locked(Path(out) / RUN_LOCK, busy=f"{out}: another marmot benchmark or supervise is running on this run"):
        return _run_stages(preset_name, preset, Path(out), case, seed, executor)


def _run_stages(preset_name: str, preset, out: Path, case, seed: int, executor: Executor) -> dict:
    stages = {
        "record": lambda: {"datasets": [str(p) for p in record_training(preset, out, case, seed, resume=True,
                                                                         executor=executor)]},
        "train": lambda: {"models": len(train_zoo(preset_name, out, case, executor))},
        "calibrate": lambda: {"frontiers": len(calibrate_anomalies(out, preset.evaluation, preset.calibration, case, seed,
                                                                   executor))},
        "mutate": lambda: {"mutants": len(search_mutants(out, preset_name, preset.evaluation, case, seed, executor))},
        "evalrecord": lambda: {"datasets": [str(p) for p in record_evaluation(preset, out, case, seed, resume=True,
                                                                             executor=executor)]},
        "score": lambda: {"rows": len(score_run(out, executor=executor))},
        "evaluate": lambda: _headline(evaluate_run(out)),
    }
    summary = {}
    for stage, run in stages.items():
        if _done(out, stage):
            summary[stage] = "cached"
            continue
        start = time.perf_counter()
        faults.stage = stage
        info = run()
        faults.failpoint("end")
        info["seconds"] = round(time.perf_counter() - start, 1)
        _mark(out, stage, info)
        summary[stage] = f"{info['seconds']} s"
    print(f"marmot benchmark --case-study {case.name} --preset {preset_name} --out {out}")
    for stage, state in summary.items():
        print(f"{stage:>12}: {state}")
    for line in json.loads((out / STAGES_DIR / "evaluate.json").read_text())["headline"]:
        print(line)
    print(f"report: {out / 'report.md'}")
    return summary


def _headline(metrics: dict) -> dict:
    """Best monitor by AUC-PRC per circuit and anomaly group: the summary line of a run."""
    best = {}
    for r in metrics["results"]:
        if r["misbehaved"] and r["auc_prc"] is not None:
            key = (r["circuit"], r["group"])
            if key not in best or r["auc_prc"] > best[key]["auc_prc"]:
                best[key] = r
    return {"headline": [f"{c:>10} {g:<23} best AUC-PRC {r['auc_prc']:.2f} {r['monitor']} ({r['episodes']} misbehaving)"
                         for (c, g), r in sorted(best.items())]}
