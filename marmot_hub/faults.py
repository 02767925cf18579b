"""Crash testing: failpoints that kill the process with SIGKILL at a chosen moment, and a harness
that kills `marmot benchmark` again and again and checks that re-running it gives the outputs of
an uninterrupted run.

    python -m marmot_hub.faults --preset smoke --out /tmp/crash [--reference RUN] [--seed 0]

A failpoint is a named moment inside a write (`episode-write`: lerobot has written an episode's
parquet but not finalized it; `episode-commit`, `json-write`, `parquet-write`, `report-write`,
`plot-write`: a temporary file is written, not yet renamed; `model-save`: the weights are saved, the
card not yet). `MARMOT_KILL_AT=STAGE/POINT:N` makes a benchmark process kill itself the N-th time
it passes POINT during STAGE, or at the end of STAGE where it passed POINT fewer times (saying on
stderr where it died); unset, a failpoint costs one environment lookup.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

KILL_AT = "MARMOT_KILL_AT"
STAGES = ("record", "train", "calibrate", "mutate", "evalrecord", "score", "evaluate")
POINTS = {"record": ["episode-write", "episode-commit"], "train": ["model-save", "json-write"],
          "calibrate": ["json-write"], "mutate": ["model-save", "json-write"],
          "evalrecord": ["episode-write", "episode-commit"], "score": ["parquet-write"],
          "evaluate": ["json-write", "plot-write", "report-write"]}  # where each stage writes
FIRED = "failpoint fired:"
stage = ""  # the benchmark stage running in this process (set by the pipeline)
_passed: dict[str, int] = {}


def failpoint(point: str) -> None:
    """Kill this process here if MARMOT_KILL_AT names this stage and point and its count is reached
    (point `end`: the stage's work is done, its marker not yet written)."""
    target = os.environ.get(KILL_AT)
    if not target:
        return
    name = f"{stage}/{point}"
    _passed[name] = _passed.get(name, 0) + 1
    if target == f"{name}:{_passed[name]}" or (point == "end" and target.startswith(f"{stage}/")):
        print(f"{FIRED} {name}:{_passed[name]}", file=sys.stderr, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)


def run_outputs(run: Path) -> dict:
    """What a run produced, for comparing two runs: datasets and their metadata, models' weights
    and configs, the model index, calibration, scores, episodes, metrics and report, less what
    measures this machine's speed (cost, training seconds) and the report's title (the folder's name)."""
    run = Path(run)
    files = sorted([*run.glob("datasets/*/data/**/*.parquet"), *run.glob("datasets/*/meta/**/*.parquet"),
                    *run.glob("datasets/*/meta/*.json"), *run.glob("models/*/model.safetensors"),
                    *run.glob("models/*/config.json"), run / "scores.parquet", run / "episodes.parquet",
                    run / "calibration.json"])
    out = {p.relative_to(run).as_posix(): p.read_bytes() for p in files if p.is_file()}
    metrics = json.loads((run / "metrics.json").read_text())
    metrics.pop("cost")
    out["metrics.json"] = metrics
    out["models/index.json"] = [{k: v for k, v in e.items() if k != "train_seconds"}
                                for e in json.loads((run / "models" / "index.json").read_text())]
    report = (run / "report.md").read_text().split("\n## ")[1:]  # the title names the folder
    out["report.md"] = [section for section in report if not section.startswith("Cost (RQ3)")]
    return out


def _benchmark(args: list[str], env: dict, timeout: float | None = None) -> tuple[int, float, str]:
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "marmot_hub.cli", "benchmark", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGKILL)
        _, err = proc.communicate()
    if proc.returncode not in (0, -signal.SIGKILL):
        raise RuntimeError(f"marmot benchmark {' '.join(args)} failed ({proc.returncode}): {err[-2000:]}")
    fired = [line.split(FIRED, 1)[1].strip() for line in err.splitlines() if FIRED in line]
    return proc.returncode, time.perf_counter() - start, fired[0] if fired else None


def kill_and_resume(args: list[str], out: Path, seed: int = 0, per_stage: int = 2, timer_kills: int = 2) -> list[dict]:
    """Run `marmot benchmark ARGS --out OUT` again and again, killing it with SIGKILL at `per_stage`
    seeded failpoints of every stage and at `timer_kills` seeded random times (in the score stage,
    the longest); returns where each run was aimed and where it died. The run is left for one
    more, uninterrupted, invocation to finish."""
    rng, schedule, kills = np.random.default_rng(seed), [], []
    for name in STAGES:
        if name == "score":
            schedule += [("timer", round(float(rng.uniform(5, 30)), 1)) for _ in range(timer_kills)]
        schedule += [(f"{name}/{point}", int(rng.integers(1, 3))) for point in rng.choice(POINTS[name], size=per_stage)]
    for where, when in schedule:
        env = dict(os.environ)
        if where != "timer":
            env[KILL_AT] = f"{where}:{when}"
        code, seconds, fired = _benchmark([*args, "--out", str(out)], env, timeout=when if where == "timer" else None)
        kills.append({"aimed_at": f"{where}:{when}", "died_at": fired or ("timer" if code else None), "seconds": round(seconds, 1)})
    return kills


def stages_killed(kills: list[dict]) -> list[str]:
    """The stages in which a failpoint killed the benchmark."""
    return sorted({k["died_at"].split("/")[0] for k in kills if k["died_at"] not in (None, "timer")})


def crash_test(preset: str, out: Path, reference: Path | None = None, seed: int = 0, case_study: str = "leorover",
               per_stage: int = 2, timer_kills: int = 2) -> dict:
    """kill_and_resume on `marmot benchmark --preset PRESET --out OUT`, then one run to the end, and
    its outputs compared with `reference` (an uninterrupted run of the same command, made first
    where none is given): the kills and the outputs that differ."""
    # serial: a failpoint kills the process it fires in, which must be the benchmark's, not a Ray worker
    out, args = Path(out), ["--case-study", case_study, "--preset", preset, "--seed", "0", "--executor", "serial"]
    if reference is None:
        reference = out.with_name(out.name + "-reference")
        _benchmark([*args, "--out", str(reference)], dict(os.environ))
    kills = kill_and_resume(args, out, seed, per_stage, timer_kills)
    _benchmark([*args, "--out", str(out)], dict(os.environ))
    got, want = run_outputs(out), run_outputs(reference)
    return {"kills": kills, "killed": sum(k["died_at"] is not None for k in kills), "stages_killed": stages_killed(kills),
            "differ": sorted(name for name in set(got) | set(want) if got.get(name) != want.get(name))}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m marmot_hub.faults", description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="smoke")
    parser.add_argument("--case-study", default="leorover")
    parser.add_argument("--out", type=Path, required=True, help="the run to kill (a new folder)")
    parser.add_argument("--reference", type=Path, help="an uninterrupted run of the same preset and seed")
    parser.add_argument("--seed", type=int, default=0, help="seeds the moments of the kills")
    parser.add_argument("--per-stage", type=int, default=2)
    parser.add_argument("--timer-kills", type=int, default=2)
    args = parser.parse_args(argv)
    result = crash_test(args.preset, args.out, args.reference, args.seed, args.case_study, args.per_stage, args.timer_kills)
    print(json.dumps(result, indent=1))
    return 0 if not result["differ"] else 1


if __name__ == "__main__":
    sys.exit(main())
