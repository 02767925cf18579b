"""`marmot train --preset smoke`: the whole zoo, loadable, carded, indexed, resumable; `marmot drive` with a model."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from huggingface_hub import ModelCard

from marmot_hub.cli import main
from marmot_hub.models import ARCHITECTURES, ModelIndex, load_model
from marmot_hub.case_studies import get_case_study
from marmot_hub.training.zoo import plan_zoo

ROLES = {"driving", "mutant", "ensemble_member", "mcdropout", "autoencoder"}


@pytest.fixture(scope="module")
def smoke_zoo(smoke, tmp_path_factory):
    """A copy of the smoke run's training recordings and of the zoo its train stage made (`train_zoo`,
    as `marmot train --preset smoke`), without the models its mutant search added after it."""
    run, zoo = smoke[0], tmp_path_factory.mktemp("zoo")
    for root in run.glob("datasets/training-*"):
        shutil.copytree(root, zoo / "datasets" / root.name, copy_function=os.link)  # read, never written
    planned = {s.name for s in plan_zoo("smoke", get_case_study("leorover"))}
    index = [e for e in ModelIndex(run / "models").entries if e["name"] in planned]
    for entry in index:  # copied: test_retraining_skips_finished_models runs `train` on them
        shutil.copytree(run / "models" / entry["name"], zoo / "models" / entry["name"])
    ModelIndex(zoo / "models").write(index)
    return zoo


def test_smoke_zoo_is_complete_and_indexed(smoke_zoo):
    index = json.loads((smoke_zoo / "models" / "index.json").read_text())
    names = [e["name"] for e in index]
    assert names == [s.name for s in plan_zoo("smoke", get_case_study("leorover"))]
    assert {e["role"] for e in index} == ROLES
    assert [e["name"] for e in index if e["role"] == "driving"] == ["leorover-dnn"]
    assert {e["kind"] for e in index if e["role"] == "autoencoder"} == {"SAE", "DAE", "CAE", "VAE"}
    mutants = [e for e in index if e["role"] == "mutant"]
    assert {e["operator"] for e in mutants} == {"HLR", "TAN", "TCL"}
    assert {e["mutant_set"] for e in mutants} == {"misbehaving", "non_misbehaving"}
    assert all(e["belongs_to"] for e in index if e["role"] != "driving")
    for group in {e["belongs_to"] for e in mutants}:  # each configuration: its ensemble and MC-dropout model
        assert sum(e["role"] == "mcdropout" and e["belongs_to"] == group for e in index) == 1


def test_every_model_reloads_with_identical_outputs(smoke_zoo):
    frames = np.random.default_rng(0).integers(0, 256, (3, 120, 160, 3), dtype=np.uint8)
    for entry in json.loads((smoke_zoo / "models" / "index.json").read_text()):
        folder = smoke_zoo / "models" / entry["name"]
        model = ARCHITECTURES[entry["architecture"]].from_pretrained(folder)
        again = load_model(folder)
        assert np.array_equal(model.predict(frames), again.predict(frames))


def test_cards_name_what_the_model_is(smoke_zoo):
    for entry in json.loads((smoke_zoo / "models" / "index.json").read_text()):
        card = ModelCard.load(smoke_zoo / "models" / entry["name"] / "README.md")
        assert card.data.library_name == "marmot_hub"
        assert "training-train-1" in card.text and "sha256" in card.text and f"Seed: {entry['seed']}" in card.text
        assert "Final validation loss" in card.text and "Intended use" in card.text and "Limitations" in card.text
        if entry["operator"]:
            assert f"`{entry['operator']}`, parameter {entry['parameter']}" in card.text


def test_retraining_skips_finished_models(smoke_zoo):
    before = {p: p.stat().st_mtime_ns for p in (smoke_zoo / "models").glob("*/model.safetensors")}
    assert main(["train", "--preset", "smoke", "--out", str(smoke_zoo)]) == 0
    assert before == {p: p.stat().st_mtime_ns for p in (smoke_zoo / "models").glob("*/model.safetensors")}


def test_drive_a_trained_model(smoke_zoo):
    proc = subprocess.run([sys.executable, "-m", "marmot_hub.cli", "drive", "--model", str(smoke_zoo / "models" / "leorover-dnn"),
                           "--circuit", "circuit-2", "--laps", "0.2", "--json"], capture_output=True, text=True)
    result = json.loads(proc.stdout)
    assert proc.returncode == 0 and set(result) >= {"frames", "laps_completed", "oob", "oob_frame"}
    proc = subprocess.run([sys.executable, "-m", "marmot_hub.cli", "drive", "--model", str(smoke_zoo / "models" / "selforacle-sae"),
                           "--circuit", "circuit-2"], capture_output=True, text=True)
    assert proc.returncode == 2 and "cannot drive" in proc.stderr


def test_train_without_recordings_exits_2(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "marmot_hub.cli", "train", "--preset", "smoke", "--out", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "no training datasets" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "marmot_hub.cli", "train", "--preset", "huge", "--out", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "no section for preset 'huge'" in proc.stderr
