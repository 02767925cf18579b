"""`marmot benchmark --preset smoke` end to end: every stage, its outputs, caching, recomputable
metrics, closed-loop OOBs, user monitors and one-line errors."""

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from marmot_hub.case_studies import get_case_study
from marmot_hub.datasets import iter_episodes, read_episodes
from marmot_hub.evaluation import compute_metrics
from marmot_hub.evaluation.protocol import ANOMALY_GROUPS
from marmot_hub.monitors import MONITOR_NAMES
from test_cli import error_line, marmot

TESTS = Path(__file__).resolve().parent
LEOROVER = get_case_study("leorover")
pytestmark = pytest.mark.slow


def test_every_output_is_there_and_well_formed(smoke):
    run, out = smoke
    for stage in ("record", "train", "calibrate", "mutate", "evalrecord", "companions", "score", "evaluate"):
        assert (run / ".stages" / f"{stage}.json").is_file()
        assert stage in out
    episodes = pd.read_parquet(run / "episodes.parquet")
    assert list(episodes.columns[:10]) == ["dataset", "episode_index", "circuit", "group", "anomaly", "severity",
                                           "onset_frame", "oob_frame", "misbehaved", "num_frames"]
    assert set(episodes["group"]) == {"threshold", "nominal", *ANOMALY_GROUPS}
    assert (episodes["misbehaved"] == episodes["oob_frame"].notna()).all()
    scores = pd.read_parquet(run / "scores.parquet")
    assert list(scores.columns) == ["monitor", "dataset", "episode_index", "frame_index", "score", "score_filtered"]
    assert set(scores["monitor"]) == set(MONITOR_NAMES)
    assert np.isfinite(scores[["score", "score_filtered"]].to_numpy()).all()
    per_episode = scores.groupby(["monitor", "dataset", "episode_index"]).size()
    frames = episodes.set_index(["dataset", "episode_index"])["num_frames"]
    for (monitor, dataset, index), n in per_episode.items():
        assert n == frames[dataset, index], (monitor, dataset, index)
    assert len(per_episode) == len(MONITOR_NAMES) * len(episodes)
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["protocol"] == "per_recording" and metrics["case_study"] == "leorover"
    assert set(metrics["thresholds"]) == set(MONITOR_NAMES)
    circuits = sorted(set(episodes["circuit"]))
    assert len(metrics["results"]) == len(MONITOR_NAMES) * len(circuits) * (1 + 2 * len(ANOMALY_GROUPS))
    assert len(metrics["reaction"]) == len(MONITOR_NAMES) * len(circuits) * len(ANOMALY_GROUPS) * len(LEOROVER.reaction_frames)
    assert {c["monitor"] for c in metrics["cost"]} == set(MONITOR_NAMES)
    report = (run / "report.md").read_text()
    for circuit in circuits:
        assert f"## Effectiveness (RQ1, RQ2): {circuit}" in report and f"## Misbehaving vs non-misbehaving (RQ5): {circuit}" in report
    plots = sorted(p.name for p in (run / "plots").glob("*.png"))
    assert {"cost.png", "nominal_scores.png", "reaction_internal.png", f"roc_pr_{circuits[0]}.png"} <= set(plots)
    for name in plots:
        assert f"plots/{name}" in report


def test_a_rerun_skips_every_finished_stage(smoke):
    """Without --seed and --threads a rerun takes those the run started with (`--threads 1`)."""
    run, _ = smoke
    code, out, err = marmot("benchmark", "--preset", "smoke", "--out", str(run))
    assert code == 0, err
    assert all(f"{stage:>12}: cached" in out for stage in ("record", "train", "calibrate", "mutate", "evalrecord", "companions", "score", "evaluate"))
    assert json.loads((run / ".stages" / "settings.json").read_text()) == {"preset": "smoke", "seed": 0, "threads": 1}


def test_a_resume_with_another_preset_seed_or_threads_exits_2(tmp_path):
    """The outputs so far were computed with the run's own settings: a resume takes them where they
    are left out, and refuses others before any work."""
    from marmot_hub.pipeline import benchmark_settings

    assert benchmark_settings(tmp_path, "smoke") == {"preset": "smoke", "seed": 0, "threads": None}
    (tmp_path / ".stages").mkdir()
    settings = tmp_path / ".stages" / "settings.json"
    settings.write_text(json.dumps({"preset": "smoke", "seed": 7, "threads": 1}))
    assert benchmark_settings(tmp_path, "smoke") == benchmark_settings(tmp_path, "smoke", 7, 1) == {"preset": "smoke", "seed": 7, "threads": 1}
    for extra, named in ((["--seed", "0"], "--seed"), (["--threads", "2"], "--threads")):
        code, _, err = marmot("benchmark", "--preset", "smoke", "--out", str(tmp_path), *extra)
        assert code == 2 and f"started with --preset smoke --seed 7 --threads 1; resume it with the same {named}," in error_line(err)
    code, _, err = marmot("benchmark", "--preset", "quick", "--out", str(tmp_path))
    assert code == 2 and "the same --preset," in error_line(err)
    settings.write_text('{"preset": "smoke"}')
    code, _, err = marmot("benchmark", "--preset", "smoke", "--out", str(tmp_path))
    assert code == 2 and f"{settings}: corrupt settings" in error_line(err)
    assert sorted(p.name for p in tmp_path.rglob("*")) == [".stages", "settings.json"]


def test_metrics_are_recomputed_from_the_two_tables_alone(smoke):
    run, _ = smoke
    recomputed = compute_metrics(pd.read_parquet(run / "episodes.parquet"), pd.read_parquet(run / "scores.parquet"),
                                 LEOROVER, json.loads((run / "cost.json").read_text()))
    assert json.loads(json.dumps(recomputed).replace("NaN", "null")) == json.loads((run / "metrics.json").read_text())


def test_every_oob_replays_from_the_recorded_actions(smoke):
    """The OOB frames come from the closed loop: the recorded commands, driven again through the
    simulator with the episode's seed, leave the road at the same frame along the same path."""
    run, _ = smoke
    replayed = 0
    for root in sorted((run / "datasets").iterdir()):
        if root.name.startswith("training-"):
            continue
        for annotation, frames in iter_episodes(root):
            if annotation["oob_frame"] is None and replayed:
                continue
            actions, world = iter(frames["action"]), LEOROVER.world
            episode = world.run_episode(world.scenario_from_record(annotation["scenario"]),
                                        world.model_driver(lambda frame: next(actions)), annotation["seed"])
            assert episode.oob_frame == annotation["oob_frame"], (root.name, annotation["episode_index"])
            assert np.array_equal(episode.frames["state"], frames["state"])
            assert np.array_equal(episode.frames["oob"], frames["oob"])
            replayed += 1
    assert replayed >= 2


def _copy(run: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    return copy


def test_a_user_monitor_is_scored_reported_and_supervises_beside_the_built_in_ones(smoke, tmp_path):
    run = _copy(smoke[0], tmp_path)
    before = pd.read_parquet(run / "scores.parquet")
    code, _, err = marmot("supervise", "--run", str(run), "--monitor", "MR2", "--monitor", "tape_monitor:build", cwd=TESTS)
    assert code == 2 and "no threshold" in error_line(err) and not (run / "supervision.json").exists()
    code, out, err = marmot("evaluate", "--run", str(run), "--monitor", "tape_monitor:build", cwd=TESTS)
    assert code == 0, err
    after = pd.read_parquet(run / "scores.parquet")
    assert set(after["monitor"]) == set(MONITOR_NAMES) | {"TapeCoverage"}
    pd.testing.assert_frame_equal(after[after["monitor"] != "TapeCoverage"].reset_index(drop=True), before)
    metrics = json.loads((run / "metrics.json").read_text())
    assert "TapeCoverage" in metrics["thresholds"] and "| TapeCoverage |" in (run / "report.md").read_text()
    assert not any(run.glob("datasets/*/meta/*.tmp"))

    code, out, err = marmot("supervise", "--run", str(run), "--monitor", "MR2", "--monitor", "tape_monitor:build",
                            "--action", "stop", "--action", "slow", "--scales", "1", "--threads", "1", cwd=TESTS)
    assert code == 0, err
    result = json.loads((run / "supervision.json").read_text())
    assert {(d["monitor"], d["action"], d["scale"]) for d in result["drives"]} == {
        (m, a, 1.0) for m in ("MR2", "TapeCoverage") for a in ("stop", "slow")}
    pooled = [r for r in result["results"] if r["circuit"] == "all" and r["group"] == "all"]
    assert len(pooled) == 4 and all(r["prevented"] + r["still_failing"] == r["failures"] > 0 for r in pooled)
    report = (run / "report.md").read_text()
    assert "## Supervision (closed loop)" in report and "| TapeCoverage | stop |" in report
    assert "plots/supervision_stop_latency2.png" in report and (run / "plots" / "supervision_slow_latency2.png").is_file()
    code, _, err = marmot("supervise", "--run", str(run), "--monitor", "MR2", "--action", "stop", "--scales", "2",
                          "--threads", "1", cwd=TESTS)  # supervised again: replaces that monitor and action alone
    assert code == 0, err
    again = json.loads((run / "supervision.json").read_text())
    assert {(d["monitor"], d["action"], d["scale"]) for d in again["drives"]} == {
        ("MR2", "stop", 2.0), ("MR2", "slow", 1.0), ("TapeCoverage", "stop", 1.0), ("TapeCoverage", "slow", 1.0)}
    assert [d for d in again["drives"] if d["monitor"] == "TapeCoverage"] == [
        d for d in result["drives"] if d["monitor"] == "TapeCoverage"]
    code, _, err = marmot("supervise", "--run", str(run), "--action", "brake", cwd=TESTS)
    assert code == 2 and "unknown safety action 'brake'" in error_line(err)


@pytest.mark.parametrize("monitor, needle", [
    ("NoSuchMonitor", "unknown monitor 'NoSuchMonitor'"),
    ("no_such_module:build", "cannot import factory"),
    ("tape_monitor:build_exploding", "monitor Exploding, episode"),
])
def test_bad_monitors_exit_2_and_write_nothing(smoke, tmp_path, monitor, needle):
    run = _copy(smoke[0], tmp_path)
    before = (run / "scores.parquet").read_bytes(), (run / "metrics.json").read_bytes()
    code, _, err = marmot("evaluate", "--run", str(run), "--monitor", monitor, cwd=TESTS)
    last = err.strip().splitlines()[-1]  # after the progress bars of what was scored before the failure
    assert code == 2 and last.startswith("marmot evaluate: error: ") and needle in last
    assert before == ((run / "scores.parquet").read_bytes(), (run / "metrics.json").read_bytes())


def test_evaluate_without_scores_exits_2(smoke, tmp_path):
    run = _copy(smoke[0], tmp_path)
    (run / "scores.parquet").unlink()
    code, _, err = marmot("evaluate", "--run", str(run))
    assert code == 2 and "scores.parquet: missing" in error_line(err)


def test_evaluation_annotations_say_who_drove_and_what_happened(smoke):
    run, _ = smoke
    for root in (run / "datasets").glob("internal-*"):
        for e in read_episodes(root):
            assert e["driver"].startswith("mutant-") and e["onset_frame"] == 0
            assert e["misbehaved"] == (e["oob_frame"] is not None) and e["target"] in ("misbehaving", "non_misbehaving")


def test_calibration_and_mutant_search_are_written_used_and_reported(smoke):
    run, _ = smoke
    calibration = json.loads((run / "calibration.json").read_text())
    searched = {p["search"] for p in calibration["probes"]}
    assert {"anomaly:contrast:circuit-1", "anomaly:cover_both_lines:circuit-2:curve", "mutant:original", "mutant:TCL"} <= searched
    for a in calibration["anomalies"]:
        assert a["role"] in ("misbehaving", "non_misbehaving") and a["laps"] >= 1
        assert (a["oob_rate"] >= 0.8) == (a["role"] == "misbehaving") and (a["oob_rate"] <= 0.2) == (a["role"] == "non_misbehaving")
    # the 'auto' contrast drive of the preset uses what calibration found for its circuit, or is not driven
    episodes = pd.read_parquet(run / "episodes.parquet")
    for circuit in ("circuit-1", "circuit-2"):
        found = {a["setting"] for a in calibration["anomalies"] if (a["kind"], a["circuit"], a["role"]) == ("contrast", circuit, "misbehaving")}
        driven = set(episodes[(episodes["circuit"] == circuit) & (episodes["anomaly"] == "contrast")]["severity"])
        assert driven == {"3"} | found
    index = json.loads((run / "models" / "index.json").read_text())
    for m in calibration["mutants"]:
        assert m["operator"] == "TCL" and m["killed"] == (m["role"] == "misbehaving") and m["seeds"] == 2
        assert m["role"] == "non_misbehaving" or m["steering_correlation"] >= calibration["responsive_correlation"]
        members = [e for e in index if e["operator"] == "TCL" and e["parameter"] == m["parameter"]]
        assert {e["mutant_set"] for e in members} == {m["role"]} and "Mutant search" in (run / "models" / m["models"][0] / "README.md").read_text()
    report = (run / "report.md").read_text()
    assert "## Frontier (calibration and mutant search)" in report and (run / "plots" / "frontier.png").is_file()
    assert f"steering correlates below {calibration['responsive_correlation']:g} with the original's has collapsed" in report
