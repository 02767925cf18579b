"""Scoring and evaluation of a run: RUN/scores.parquet -> metrics.json, report.md, plots/ (SPEC §5-§10)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

from marmot_hub.errors import MarmotError
from marmot_hub.case_studies import run_case_study
from marmot_hub.evaluation.protocol import ANOMALY_GROUPS, compute_metrics, paper_auc
from marmot_hub.evaluation.scoring import EPISODE_COLUMNS, episodes_table, score_run
from marmot_hub.faults import failpoint
from marmot_hub.files import write_json_atomic

SCORE_COLUMNS = ["monitor", "dataset", "episode_index", "frame_index", "score", "score_filtered"]


def read_result_table(path: Path, columns: list[str]) -> pd.DataFrame:
    if not path.is_file():
        raise MarmotError(f"{path}: missing (run `marmot score --out {path.parent}` first)")
    try:
        table = pd.read_parquet(path)
    except Exception as exc:
        raise MarmotError(f"{path}: not a readable parquet table ({type(exc).__name__})") from None
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise MarmotError(f"{path}: missing column(s) {', '.join(missing)}; expected {', '.join(columns)}")
    return table


def _finite(obj):
    """JSON without NaN: undefined values are null (SPEC §8)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def evaluate_run(run: Path, monitors: list[str] = ()) -> dict:
    """metrics.json, plots and report.md of a scored run; `monitors` (module:factory) are scored
    first on the run's existing episodes and evaluated beside the others."""
    from marmot_hub.evaluation.plots import (cost_bars, frontier_curves, nominal_distributions, reaction_curves, roc_pr_curves,
                                             supervision_frontiers)
    from marmot_hub.frontier.probes import CalibrationFile
    from marmot_hub.evaluation.protocol import evaluation_of, metrics_of
    from marmot_hub.evaluation.report import render_report

    run = Path(run)
    case = run_case_study(run)
    if monitors:
        score_run(run, list(monitors))
    episodes = read_result_table(run / "episodes.parquet", EPISODE_COLUMNS)
    scores = read_result_table(run / "scores.parquet", SCORE_COLUMNS)
    cost_file = run / "cost.json"
    cost = json.loads(cost_file.read_text()) if cost_file.is_file() else {}
    ev = evaluation_of(episodes, scores, case)
    metrics = _finite(metrics_of(ev, case, cost))
    write_json_atomic(run / "metrics.json", metrics)
    plots_dir = run / "plots"
    plots_dir.mkdir(exist_ok=True)
    plots = [*reaction_curves(pd.DataFrame(metrics["reaction"]), ev.circuits, ev.groups, plots_dir), nominal_distributions(ev, plots_dir),
             *roc_pr_curves(ev, plots_dir)]
    if metrics["cost"]:
        plots.append(cost_bars(metrics["cost"], case.fps, plots_dir))
    calibration = CalibrationFile(run).read() if CalibrationFile(run).path.is_file() else None
    if calibration and calibration["probes"]:
        plots.append(frontier_curves(calibration, plots_dir))
    supervision_file = run / "supervision.json"  # `marmot supervise`'s results, where it ran
    supervision = json.loads(supervision_file.read_text()) if supervision_file.is_file() else None
    if supervision:
        plots += supervision_frontiers(supervision, plots_dir)
    tmp = run / ".report.md.tmp"
    tmp.write_text(render_report(metrics, plots, run, case, calibration, supervision))
    failpoint("report-write")
    tmp.replace(run / "report.md")
    return metrics


__all__ = ["ANOMALY_GROUPS", "EPISODE_COLUMNS", "SCORE_COLUMNS", "compute_metrics", "episodes_table", "evaluate_run", "paper_auc", "read_result_table",
           "score_run"]
