"""`marmot benchmark`: every stage in order, each cached by a marker written when it completes.

record -> train -> calibrate (anomaly intensities at the model's frontier) -> mutate (mutant
search) -> evalrecord (closed-loop evaluation recordings) -> companions (the Ensemble and MC-dropout
models of the mutants whose drive left the road, where the preset asks for them) -> score -> evaluate. A stage's
outputs are complete before its marker is written; a stage cut off halfway resumes (recordings,
models, per-dataset scores) or is redone (evaluation) on the next run."""

from __future__ import annotations

import json
import time
from pathlib import Path

from marmot_hub import faults
from marmot_hub.errors import MarmotError
from marmot_hub.evaluation import evaluate_run, score_run
from marmot_hub.evaluation.protocol import check_protocol
from marmot_hub.executor import SERIAL, Executor
from marmot_hub.files import RUN_LOCK, locked, write_json_atomic
from marmot_hub.frontier.calibration import calibrate_anomalies
from marmot_hub.frontier.mutants import search_mutants
from marmot_hub.record import load_preset, record_evaluation, record_training
from marmot_hub.training.zoo import train_companions, train_zoo

STAGES_DIR = ".stages"
SETTINGS = "settings"  # RUN/.stages/settings.json: the preset, seed and torch threads a run computes with


def _done(out: Path, stage: str) -> bool:
    return (out / STAGES_DIR / f"{stage}.json").is_file()


def _mark(out: Path, stage: str, info: dict) -> None:
    """Atomically note that a stage finished (what it produced, how long it took)."""
    (out / STAGES_DIR).mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / STAGES_DIR / f"{stage}.json", info)


def benchmark_settings(out: Path, preset: str, seed: int | None = None, threads: int | None = None) -> dict:
    """The preset, seed and torch threads per task of a benchmark run: those it was started with,
    which a resume takes where it is not given them, as the outputs so far were computed with them
    (threads change a model's last bits, and the drives after it). Given ones that differ are an
    error. A new run: the given ones, seed 0 and threads None (the executor's default) otherwise."""
    file = Path(out) / STAGES_DIR / f"{SETTINGS}.json"
    given = {"preset": preset, "seed": seed, "threads": threads}
    if not file.is_file():
        return {**given, "seed": seed or 0}
    try:
        started = json.loads(file.read_text())
    except ValueError:
        started = None
    if not (isinstance(started, dict) and set(started) == set(given)):
        raise MarmotError(f"{file}: corrupt settings (expected JSON with {', '.join(given)})")
    differ = [key for key, value in given.items() if value is not None and value != started[key]]
    if differ:
        raise MarmotError(f"{out}: started with {' '.join(f'--{k} {v}' for k, v in started.items())}; resume it with the "
                          f"same {', '.join(f'--{k}' for k in differ)}, or without --seed and --threads")
    return started


def run_benchmark(preset_name: str, out: Path, case, seed: int = 0, executor: Executor = SERIAL) -> dict:
    """Run the stages of a case study's benchmark that are not done yet, each stage's tasks through
    the executor; a stage cut off halfway resumes where it stopped. The run keeps the preset, seed
    and torch threads it started with (benchmark_settings); a resume with others is an error."""
    import torch

    check_protocol(case)
    preset = load_preset(preset_name, case)
    out = Path(out)
    with locked(out / RUN_LOCK, busy=f"{out}: another marmot benchmark or supervise is running on this run"):
        settings = benchmark_settings(out, preset_name, seed, executor.threads or torch.get_num_threads())
        if not _done(out, SETTINGS):
            _mark(out, SETTINGS, settings)
        return _run_stages(preset_name, preset, out, case, seed, executor)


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
        "companions": lambda: {"models": len(train_companions(preset_name, out, case, executor))},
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
    print(f"{'executor':>12}: {executor.describe()}")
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
