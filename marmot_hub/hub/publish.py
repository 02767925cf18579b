"""`marmot publish` and `marmot pull`: datasets, models (with cards) and results to and from a hub.

Two backends behind the same calls: `local:PATH` (marmot_hub.hub.local.LocalHub) and `hf`
(huggingface_hub: HfApi, snapshot_download; datasets through lerobot's own push_to_hub). What is
uploaded is staged in a temporary folder first, so a failed publish leaves the run untouched, and
the revision pulled is recorded in the pulled folder's `.marmot_pull.json`.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from marmot_hub.errors import MarmotError
from marmot_hub.files import write_json_atomic
from marmot_hub.hub.cards import TAGS, dataset_card, dataset_description, driving_results, model_card, mutant_results, results_readme
from marmot_hub.hub.local import REPO_TYPES, LocalHub
from marmot_hub.models.index import ModelIndex

PULL_RECORD = ".marmot_pull.json"
MODEL_ENTRY = "marmot_index.json"  # a model's entry of RUN/models/index.json, so pulled models rebuild it
RESULT_FILES = ("metrics.json", "report.md", "episodes.parquet", "scores.parquet", "cost.json")


def parse_target(text: str) -> tuple[str, str | None]:
    """`local:PATH` -> ("local", PATH); `hf` or `hf:NAMESPACE` -> ("hf", NAMESPACE or None)."""
    kind, _, rest = text.partition(":")
    if kind == "local" and rest:
        return "local", rest
    if kind == "hf":
        return "hf", rest or None
    raise MarmotError(f"hub {text!r}: expected local:PATH or hf[:NAMESPACE]")


class HfBackend:
    """The Hugging Face Hub; the token comes from HF_TOKEN or `hf auth login` as usual."""

    def __init__(self):
        from huggingface_hub import HfApi

        self.api = HfApi()

    def upload_folder(self, folder: Path, repo_id: str, repo_type: str, message: str = "") -> tuple[str, bool]:
        self.api.create_repo(repo_id, repo_type=repo_type, exist_ok=True)
        commit = self.api.upload_folder(folder_path=str(folder), repo_id=repo_id, repo_type=repo_type, commit_message=message or "marmot publish")
        return commit.oid, True

    def upload_dataset(self, root: Path, repo_id: str) -> tuple[str, bool]:
        """lerobot's push_to_hub (files, its dataset card extended by ours, version tag)."""
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        LeRobotDataset(repo_id, root=root, video_backend="pyav").push_to_hub(
            tags=TAGS, license="mit", dataset_description=dataset_description(root))
        return self.api.dataset_info(repo_id).sha, True

    def types_of(self, repo_id: str) -> list[str]:
        return [t for t in REPO_TYPES if self.api.repo_exists(repo_id, repo_type=t)]

    def download(self, repo_id: str, repo_type: str, revision: str | None, out: Path) -> str:
        from huggingface_hub import snapshot_download

        info = self.api.repo_info(repo_id, repo_type=repo_type, revision=revision)
        snapshot_download(repo_id, repo_type=repo_type, revision=info.sha, local_dir=out)
        return info.sha


class LocalBackend:
    def __init__(self, path: str):
        self.hub = LocalHub(Path(path))

    def upload_folder(self, folder, repo_id, repo_type, message=""):
        return self.hub.upload_folder(folder, repo_id, repo_type, message)

    def upload_dataset(self, root: Path, repo_id: str):
        with tempfile.TemporaryDirectory(prefix="marmot-publish-") as tmp:
            stage = Path(tmp) / "repo"
            shutil.copytree(root, stage, ignore=shutil.ignore_patterns("images", ".*"))
            dataset_card(root, repo_id).save(stage / "README.md")
            return self.hub.upload_folder(stage, repo_id, "dataset", f"dataset {root.name}")

    def types_of(self, repo_id):
        return self.hub.types_of(repo_id)

    def download(self, repo_id, repo_type, revision, out):
        folder, revision = self.hub.resolve(repo_id, repo_type, revision)
        shutil.copytree(folder, out)
        return revision


def backend(kind: str, where: str | None):
    return LocalBackend(where) if kind == "local" else HfBackend()


def publish_run(run: Path, to: str, namespace: str | None = None) -> list[dict]:
    """Every dataset, every model (card with this run's results) and the results of a run."""
    run = Path(run)
    kind, where = parse_target(to)
    namespace = namespace or (where if kind == "hf" and where else "marmot")
    hub = backend(kind, where)
    models, metrics_file = ModelIndex(run / "models"), run / "metrics.json"
    if not (run / "datasets").is_dir():
        raise MarmotError(f"{run / 'datasets'}: no datasets to publish (not a run folder?)")
    index = models.entries if models.exists() else []
    metrics = json.loads(metrics_file.read_text()) if metrics_file.is_file() else None
    episodes = pd.read_parquet(run / "episodes.parquet") if (run / "episodes.parquet").is_file() else None
    published = []

    def note(repo_type, repo_id, revision, created):
        published.append({"repo_type": repo_type, "repo_id": repo_id, "revision": revision, "new_revision": created})

    for root in tqdm(sorted(p.parent.parent for p in (run / "datasets").glob("*/meta/info.json")), desc="publish datasets", unit="dataset"):
        note("dataset", f"{namespace}/{root.name}", *hub.upload_dataset(root, f"{namespace}/{root.name}"))
    prefix = f"{namespace}/"
    for entry in tqdm(index, desc="publish models", unit="model"):
        folder = run / "models" / entry["name"]
        results = []
        if metrics and entry["role"] == "driving":
            results = driving_results(metrics, prefix)
        elif episodes is not None and entry["role"] == "mutant":
            results = mutant_results(episodes, entry["name"], prefix)
        with tempfile.TemporaryDirectory(prefix="marmot-publish-") as tmp:
            stage = Path(tmp) / "repo"
            shutil.copytree(folder, stage, ignore=shutil.ignore_patterns(".*"))
            model_card(folder, entry["name"], results).save(stage / "README.md")
            write_json_atomic(stage / MODEL_ENTRY, entry)
            note("model", f"{namespace}/{entry['name']}", *hub.upload_folder(stage, f"{namespace}/{entry['name']}", "model", f"model {entry['name']}"))
    if metrics:
        with tempfile.TemporaryDirectory(prefix="marmot-publish-") as tmp:
            stage = Path(tmp) / "repo"
            stage.mkdir()
            for name in RESULT_FILES:
                if (run / name).is_file():
                    shutil.copy2(run / name, stage / name)
            if (run / "plots").is_dir():
                shutil.copytree(run / "plots", stage / "plots")
            (stage / "README.md").write_text(results_readme(metrics, run.name))
            repo_id = f"{namespace}/{run.name}-results"
            note("dataset", repo_id, *hub.upload_folder(stage, repo_id, "dataset", f"results of {run.name}"))
    return published


def pull(repo_id: str, source: str, out: Path, revision: str | None = None, repo_type: str | None = None) -> dict:
    """Fetch one repository's files into out (a new folder); a model pulled into RUN/models/<name>
    joins RUN/models/index.json, so a run can be assembled from pulls."""
    kind, where = parse_target(source)
    hub = backend(kind, where)
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise MarmotError(f"{out}: exists and is not empty; pull into a new folder")
    if repo_type is None:
        types = hub.types_of(repo_id)
        if not types:
            raise MarmotError(f"{repo_id}: no such dataset or model in {source}")
        if len(types) > 1:
            raise MarmotError(f"{repo_id}: both a dataset and a model in {source}; give --repo-type dataset or model")
        repo_type = types[0]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.pull-tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    got = hub.download(repo_id, repo_type, revision, tmp)
    record = {"repo_id": repo_id, "repo_type": repo_type, "revision": got, "source": source}
    write_json_atomic(tmp / PULL_RECORD, record)
    if out.exists():
        out.rmdir()
    os.replace(tmp, out)
    if repo_type == "model" and (out / MODEL_ENTRY).is_file() and out.parent.name == "models":
        ModelIndex(out.parent).add(json.loads((out / MODEL_ENTRY).read_text()))
    return record
