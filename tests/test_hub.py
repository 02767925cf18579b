"""Publishing to and pulling from a local hub: round trip, cards, revisions."""

import json
import os
import shutil

import pandas as pd
import pytest
import yaml
from huggingface_hub import DatasetCard, ModelCard

from marmot_hub.case_studies import get_case_study
from marmot_hub.cli import main
from marmot_hub.evaluation import compute_metrics, episodes_table
from marmot_hub.evaluation.scoring import score_dataset
from marmot_hub.executor import torch_threads
from marmot_hub.faults import run_outputs
from marmot_hub.monitors import MONITOR_NAMES
from test_cli import error_line, marmot

LEOROVER = get_case_study("leorover")

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def published(smoke, tmp_path_factory):
    run, _ = smoke
    hub = tmp_path_factory.mktemp("hub")
    code, out, err = marmot("publish", "--run", str(run), "--to", f"local:{hub}")
    assert code == 0, err
    return run, hub, out


def test_round_trip_gives_the_same_metrics(published, tmp_path):
    run, hub, _ = published
    copy = tmp_path / "pulled"
    repos = [("datasets", root.name) for root in sorted((run / "datasets").iterdir())]
    repos += [("models", entry["name"]) for entry in json.loads((run / "models" / "index.json").read_text())]
    for kind, name in repos:  # in this process: the command line's own pulls are the tests below
        assert main(["pull", f"marmot/{name}", "--from", f"local:{hub}", "--out", str(copy / kind / name)]) == 0
    assert json.loads((copy / "models" / "index.json").read_text()) == json.loads((run / "models" / "index.json").read_text())
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from marmot_hub.models import LeoRoverNet

    ds = LeRobotDataset("marmot/nominal-circuit-1", root=copy / "datasets" / "nominal-circuit-1")
    assert ds.num_episodes >= 1
    LeoRoverNet.from_pretrained(copy / "models" / "leorover-dnn")
    assert json.loads((copy / "models" / "leorover-dnn" / ".marmot_pull.json").read_text())["revision"]
    for name, data in run_outputs(run).items():  # every dataset and model file as published
        if name.startswith(("datasets/", "models/")) and isinstance(data, bytes):
            assert (copy / name).read_bytes() == data, name
    scores = pd.read_parquet(run / "scores.parquet")
    for name in ("nominal-circuit-2", "internal-circuit-1"):  # the original model's drives and the mutants'
        with torch_threads(1):  # as the smoke run was scored
            table, _ = score_dataset(copy / "datasets" / name, list(MONITOR_NAMES), copy / "models")
        expected = scores[scores["dataset"] == name].sort_values(["monitor", "episode_index", "frame_index"])
        pd.testing.assert_frame_equal(table.sort_values(["monitor", "episode_index", "frame_index"]).reset_index(drop=True),
                                      expected.reset_index(drop=True))
    original = json.loads((run / "metrics.json").read_text())
    pulled = compute_metrics(episodes_table(copy), scores, LEOROVER, json.loads((run / "cost.json").read_text()))
    assert json.loads(json.dumps(pulled).replace("NaN", "null")) == original


def test_cards_parse_and_carry_the_results(published):
    run, hub, _ = published
    metrics = json.loads((run / "metrics.json").read_text())
    (folder,) = (hub / "models" / "marmot" / "leorover-dnn" / "revisions").iterdir()
    card = ModelCard.load(folder / "README.md")
    assert yaml.safe_load((folder / "README.md").read_text().split("---")[1])["model-index"]
    got = {(r.metric_name, r.dataset_name, r.dataset_config, r.metric_type): r.metric_value for r in card.data.eval_results}
    want = {(f"{r['monitor']} {k}", f"{r['group']} {r['circuit']}", "misbehaving" if r["misbehaved"] else "non-misbehaving", k): r[k]
            for r in metrics["results"] for k in ("tpr", "fpr", "precision", "f1", "auc_roc", "auc_prc") if r[k] is not None}
    assert got == pytest.approx(want)
    (mutant,) = (hub / "models" / "marmot" / "mutant-hlr-0.02-1" / "revisions").iterdir()
    assert {r.metric_type for r in ModelCard.load(mutant / "README.md").data.eval_results} == {"episodes", "oob_rate"}
    for repo in (hub / "datasets" / "marmot").iterdir():
        (rev,) = (repo / "revisions").iterdir()
        card = DatasetCard.load(rev / "README.md")
        if (rev / "meta" / "info.json").is_file():  # a recording's card shows its info.json, as lerobot's does
            shown = card.text.split("```json\n")[1].split("\n```")[0]
            assert json.loads(shown) == json.loads((rev / "meta" / "info.json").read_text())
    (results,) = (hub / "datasets" / "marmot" / f"{run.name}-results" / "revisions").iterdir()
    assert "## Leaderboard" in (results / "README.md").read_text() and (results / "metrics.json").is_file()


def test_a_changed_run_gets_a_new_revision_and_the_old_one_stays_pullable(published, tmp_path):
    run, hub, _ = published
    changed = tmp_path / "run"
    shutil.copytree(run, changed)
    card = changed / "models" / "leorover-dnn" / "README.md"
    card.write_text(card.read_text() + "\nRetrained note.\n")
    code, out, err = marmot("publish", "--run", str(changed), "--to", f"local:{hub}")
    assert code == 0, err
    assert "marmot/leorover-dnn" in out and "new revision" in [l for l in out.splitlines() if "marmot/leorover-dnn " in l][0]
    assert "unchanged" in [l for l in out.splitlines() if "marmot/nominal-circuit-1 " in l][0]
    history = json.loads((hub / "models" / "marmot" / "leorover-dnn" / "history.json").read_text())
    assert len(history) == 2 and history[1]["parent"] == history[0]["revision"]
    first = tmp_path / "first"
    code, _, err = marmot("pull", "marmot/leorover-dnn", "--from", f"local:{hub}", "--out", str(first), "--revision", history[0]["revision"][:8])
    assert code == 0, err
    assert "Retrained note." not in (first / "README.md").read_text()
    latest = tmp_path / "latest"
    assert marmot("pull", "marmot/leorover-dnn", "--from", f"local:{hub}", "--out", str(latest))[0] == 0
    assert "Retrained note." in (latest / "README.md").read_text()
    assert json.loads((first / ".marmot_pull.json").read_text())["revision"] == history[0]["revision"]


@pytest.mark.parametrize("args, needle", [
    (["pull", "marmot/nothing", "--from", "local:{hub}", "--out", "{tmp}/x"], "no such dataset or model"),
    (["pull", "marmot/leorover-dnn", "--from", "local:{hub}", "--out", "{tmp}/x", "--revision", "ffff"], "not found"),
    (["pull", "marmot/leorover-dnn", "--from", "ftp://x", "--out", "{tmp}/x"], "expected local:PATH or hf"),
])
def test_bad_pulls_exit_2(published, tmp_path, args, needle):
    _, hub, _ = published
    code, _, err = marmot(*[a.format(hub=hub, tmp=tmp_path) for a in args])
    assert code == 2 and needle in error_line(err)


@pytest.mark.hf
@pytest.mark.skipif(not (os.environ.get("HF_TOKEN") and os.environ.get("MARMOT_HF_TEST_NAMESPACE")),
                    reason="needs HF_TOKEN and MARMOT_HF_TEST_NAMESPACE (a namespace the token may write to)")
def test_publish_to_and_pull_from_the_real_hub(published, tmp_path):
    run, _, _ = published
    namespace = os.environ["MARMOT_HF_TEST_NAMESPACE"]
    code, _, err = marmot("publish", "--run", str(run), "--to", f"hf:{namespace}")
    assert code == 0, err
    code, _, err = marmot("pull", f"{namespace}/leorover-dnn", "--from", "hf", "--out", str(tmp_path / "m"))
    assert code == 0, err
    ModelCard.load(tmp_path / "m" / "README.md")
