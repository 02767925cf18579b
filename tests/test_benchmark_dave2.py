"""`marmot benchmark --case-study dave2 --preset smoke` end to end: the per-OOB-episode protocol on
closed-loop recordings of the road world, weather and ThirdEye's mutants, and the paper's tables."""

import json
import os
import shutil

import numpy as np
import pandas as pd
import pytest

from marmot_hub.case_studies import get_case_study
from marmot_hub.datasets import iter_episodes, read_episodes
from marmot_hub.evaluation import compute_metrics
from marmot_hub.evaluation.cases import protocol_cases
from marmot_hub.monitors import MONITOR_NAMES
from test_cli import marmot

DAVE2 = get_case_study("dave2")
pytestmark = pytest.mark.slow
NOT_ON_MUTANTS = {"Ensemble", "MCDropout"}  # smoke trains one seed and no MC-dropout twin per mutant


def test_every_output_is_there_and_well_formed(dave2_smoke):
    run, out = dave2_smoke
    assert all(f"{stage:>12}:" in out for stage in ("record", "train", "calibrate", "mutate", "evalrecord", "companions", "score", "evaluate"))
    episodes = pd.read_parquet(run / "episodes.parquet")
    assert set(episodes["group"]) == {"nominal", "external_environmental", "internal"}
    assert set(episodes.loc[episodes["group"] == "internal", "anomaly"]) == {"RAW", "ACH", "RCD", "TCL", "LCH", "TRD"}
    assert (episodes["group"] == "internal").sum() == 18 + 1  # ThirdEye's 18 and the mutant search's one
    assert all(list(f) == sorted(f) and (len(f) > 0) == m for f, m in zip(episodes["oob_frames"], episodes["misbehaved"]))
    for root in sorted((run / "datasets").iterdir()):
        info = json.loads((root / "meta" / "info.json").read_text())
        assert info["fps"] == 30 and info["features"]["observation.images.front"]["shape"] == [160, 320, 3]
        side = "observation.images.left" in info["features"]
        assert side == root.name.startswith("training-")  # the evaluation drives hold the camera the model drives with
    scores = pd.read_parquet(run / "scores.parquet")
    assert set(scores["monitor"]) == set(MONITOR_NAMES) and np.isfinite(scores["score_filtered"]).all()
    mutant_drives = set(episodes.loc[episodes["group"] == "internal", "dataset"])
    for monitor, rows in scores.groupby("monitor"):
        on_mutants = rows["dataset"].isin(mutant_drives).any()
        assert on_mutants == (monitor not in NOT_ON_MUTANTS), monitor
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["protocol"] == "per_oob_episode" and metrics["groups"] == ["external_environmental", "internal"]
    assert len(metrics["results"]) == len(MONITOR_NAMES) * (1 + 2 * 2)
    assert sorted({r["reaction_frames"] for r in metrics["reaction"]}) == list(range(0, 301, 30))
    nominal = [r for r in metrics["results"] if r["group"] == "nominal"]
    assert all(r["episodes"] == 10 and r["fpr"] is not None for r in nominal)
    report = (run / "report.md").read_text()
    assert "## The paper's table beside ours: Dave-2 evaluation results" in report
    assert "## The paper's table beside ours: Dave-2 evaluation AUC results" in report
    assert "| MR5 |" in report and "(0.54)" in report  # the paper's external TPR of MR5 beside ours
    assert "**Not scored**" in report and "Ensemble, MCDropout on lake / Internal" in report
    for name in ("reaction_external_environmental.png", "reaction_internal.png", "nominal_scores.png", "roc_pr_lake.png"):
        assert (run / "plots" / name).is_file() and f"plots/{name}" in report


def test_weather_calibrated_and_mutants_searched_at_the_frontier_are_driven_and_reported(dave2_smoke):
    """The smoke preset calibrates fog over ThirdEye's 10..100 % and drives `fog:auto` for each set
    calibration found an intensity for (a probe lap either leaves the road or not: one set at least);
    its mutant search probes TRD at its strongest, which one lap a side cannot kill."""
    run, _ = dave2_smoke
    calibration = json.loads((run / "calibration.json").read_text())
    assert {p["search"] for p in calibration["probes"]} == {"anomaly:fog:lake", "mutant:original", "mutant:TRD"}
    [trd] = calibration["mutants"]
    assert (trd["operator"], trd["parameter"], trd["role"], trd["killed"], trd["laps"]) == ("TRD", 0.95, "non_misbehaving", False, 1)
    index = json.loads((run / "models" / "index.json").read_text())
    assert [e["mutant_set"] for e in index if e.get("operator") == "TRD"] == ["non_misbehaving"]
    assert "Mutant search" in (run / "models" / trd["models"][0] / "README.md").read_text()
    assert all(10 <= p["value"] <= 100 and p["group"] == "external_environmental"
               for p in calibration["probes"] if p["search"].startswith("anomaly:"))
    found = calibration["anomalies"]
    assert found and all((a["kind"], a["group"], a["placement"]) == ("fog", "external_environmental", None) for a in found)
    episodes = pd.read_parquet(run / "episodes.parquet")
    fog = episodes[episodes["anomaly"] == "fog"]
    assert sorted(zip(fog["target"], fog["severity"])) == sorted([("misbehaving", "100")] + [(a["role"], a["setting"]) for a in found])
    assert "## Frontier (calibration and mutant search)" in (run / "report.md").read_text() and (run / "plots" / "frontier.png").is_file()


def test_metrics_are_recomputed_from_the_two_tables_alone(dave2_smoke):
    run, _ = dave2_smoke
    recomputed = compute_metrics(pd.read_parquet(run / "episodes.parquet"), pd.read_parquet(run / "scores.parquet"),
                                 DAVE2, json.loads((run / "cost.json").read_text()))
    assert json.loads(json.dumps(recomputed).replace("NaN", "null")) == json.loads((run / "metrics.json").read_text())


def test_every_oob_episode_replays_from_the_recorded_steering(dave2_smoke):
    """The OOB episodes come from the closed loop: the recorded steering, driven again through the
    road world with the episode's seed, leaves the road at the same frames along the same path."""
    run, _ = dave2_smoke
    world, replayed = DAVE2.world, 0
    for root in sorted((run / "datasets").iterdir()):
        if root.name.startswith("training-"):
            continue
        for annotation, frames in iter_episodes(root):
            if not annotation["oob_frames"] and replayed:
                continue
            actions = iter(frames["action"])
            episode = world.run_episode(world.scenario_from_record(annotation["scenario"]),
                                        world.model_driver(lambda frame: next(actions)), annotation["seed"])
            assert list(episode.oob_frames) == annotation["oob_frames"], (root.name, annotation["episode_index"])
            assert np.array_equal(episode.frames["state"], frames["state"])
            replayed += 1
    assert replayed >= 2


def test_cases_are_cut_as_the_protocol_says(dave2_smoke):
    """Each counted OOB episode starts at 0 or 2 frames after a recovery and lasts more than 100 frames."""
    run, _ = dave2_smoke
    episodes = pd.read_parquet(run / "episodes.parquet")
    cases = protocol_cases(episodes, "per_oob_episode")
    by_recording = episodes.set_index(["dataset", "episode_index"])
    for _, c in cases[cases["misbehaved"] & ~cases["group"].isin(["threshold", "nominal"])].iterrows():
        e = by_recording.loc[(c["dataset"], c["episode_index"])]
        assert c["end"] in list(e["oob_frames"]) and c["end"] - c["start"] > 100
        assert c["start"] == 0 or c["start"] - 2 in list(e["recovery_frames"])
    nominal = cases[cases["group"].isin(["threshold", "nominal"])]
    (n,) = episodes.loc[episodes["group"] == "nominal", "num_frames"]
    assert nominal.iloc[0]["end"] == int(np.ceil(0.2 * n)) and len(nominal) == 11
    assert len(set((nominal["end"] - nominal["start"]).iloc[1:])) == 1  # 10 equal parts


def test_a_rerun_skips_every_finished_stage(dave2_smoke):
    run, _ = dave2_smoke
    code, out, err = marmot("benchmark", "--case-study", "dave2", "--preset", "smoke", "--out", str(run))
    assert code == 0, err
    assert all(f"{stage:>12}: cached" in out for stage in ("record", "train", "calibrate", "mutate", "evalrecord", "companions", "score", "evaluate"))


def test_annotations_record_every_oob_episode(dave2_smoke):
    run, _ = dave2_smoke
    for root in sorted((run / "datasets").glob("internal-*")):
        for a in read_episodes(root):
            assert a["driver"].startswith("mutant-") and len(a["recovery_frames"]) >= len(a["oob_frames"]) - 1


def test_supervise_drives_the_road_world_again(dave2_smoke, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(dave2_smoke[0], run, copy_function=os.link)  # every file supervise writes is replaced, never edited
    code, _, err = marmot("supervise", "--run", str(run), "--monitor", "MR1", "--action", "handover", "--action", "stop",
                          "--scales", "0.5,1")
    assert code == 0, err
    result = json.loads((run / "supervision.json").read_text())
    drives = pd.DataFrame(result["drives"])
    assert set(drives["action"]) == {"handover", "stop"} and "nominal" in set(drives["group"])
    assert drives["redriven"].any() and (drives.loc[~drives["redriven"], "interventions"] == 0).all()
    stops = drives[(drives["action"] == "stop") & drives["redriven"]]
    assert (stops["stopped"] | stops["oob"]).all()  # every stop that took effect ended the drive, unless the car left the road first
    for r in result["results"]:
        assert r["prevented"] + r["still_failing"] == r["failures"]
    assert "## Supervision (closed loop)" in (run / "report.md").read_text()


def test_companions_of_the_failing_mutants_are_the_models_a_larger_zoo_holds(dave2_smoke, tmp_path, monkeypatch):
    """`companion_seeds` (quick: 3; smoke: 0, so here patched to 2): after the evaluation drives, the
    mutant configurations whose drive left the road get more seeds and an MC-dropout twin, the very
    models (names, seeds, configs) of a zoo training that many seeds and twins for every mutant, and
    with them the Ensemble and MC Dropout monitors of that drive."""
    from dataclasses import replace

    from marmot_hub.monitors import MonitorContext, build_monitor
    from marmot_hub.training import zoo

    run = dave2_smoke[0]
    episodes = pd.read_parquet(run / "episodes.parquet")
    failing = episodes.loc[(episodes["group"] == "internal") & episodes["misbehaved"], "driver"].tolist()
    assert zoo.failing_mutants(run) == failing and failing
    assert zoo.plan_companions("smoke", run, DAVE2) == []  # smoke asks for none

    load_recipe = zoo.load_recipe

    def mutants_recipe(**changes):  # the preset's recipes, the mutants' with these changes
        monkeypatch.setattr(zoo, "load_recipe", lambda family, preset, case: replace(load_recipe(family, preset, case), **changes)
                            if family == "mutants" else load_recipe(family, preset, case))

    mutants_recipe(companion_seeds=2)
    companions = zoo.plan_companions("smoke", run, DAVE2)
    groups = list(dict.fromkeys(s.belongs_to for s in companions))
    assert groups == list(dict.fromkeys(n.rsplit("-", 1)[0] for n in failing))
    assert [s.name for s in companions] == [f"{g}-{k}" for g in groups for k in ("1", "2", "mcdropout")]
    mutants_recipe(models_per_config=2, mcdropout=True)
    larger = {s.name: s for s in zoo.plan_zoo("smoke", DAVE2)}
    for spec in companions:
        if spec.name in larger:  # the ThirdEye mutants (a searched one's parameter comes from the search)
            assert spec == larger[spec.name]
    assert sum(s.name in larger for s in companions) >= 3

    copy = tmp_path / "run"
    for root in [*run.glob("datasets/training-*"), *run.glob("datasets/internal-*")]:
        shutil.copytree(root, copy / "datasets" / root.name, copy_function=os.link)  # read, never written
    driver = failing[0]
    entries = [e for e in json.loads((run / "models" / "index.json").read_text()) if e["role"] != "mutant" or e["name"] == driver]
    for entry in entries:
        shutil.copytree(run / "models" / entry["name"], copy / "models" / entry["name"], copy_function=os.link)
    (copy / "models" / "index.json").write_text(json.dumps(entries))
    mutants_recipe(companion_seeds=2)
    monkeypatch.setattr(zoo, "failing_mutants", lambda _: [driver])  # the copy holds one of the failing mutants
    trained = zoo.train_companions("smoke", copy, DAVE2)
    assert [e["name"] for e in trained] == [s.name for s in companions if s.belongs_to == driver.rsplit("-", 1)[0]]
    frames = next(iter_episodes(copy / "datasets" / "internal-lake"))[1]["image"][:8]
    context = MonitorContext(copy / "models", driver)
    for name in NOT_ON_MUTANTS:
        scores = build_monitor(name, context).score(frames)
        assert scores.shape == (8,) and np.isfinite(scores).all() and scores.max() > 0
