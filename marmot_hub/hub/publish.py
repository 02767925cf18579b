"""`marmot publish` and `marmot pull`: datasets, models (with cards) and results to and from a hub.

Two backends behind the same calls: `local:PATH` (marmot_hub.hub.local.LocalHub) and `hf`
(huggingface_hub: HfApi, snapshot_download; a dataset as lerobot's push_to_hub publishes it: its
files without the temporary images, lerobot's card, the codebase-version tag). What is uploaded is
staged in a temporary folder first, with the sha256 of every file (`marmot_checksums.json`), so a
failed publish leaves the run untouched; a pull is verified against those checksums before the
folder appears, and the revision pulled is recorded in the pulled folder's `.marmot_pull.json`.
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
from marmot_hub.hub.cards import dataset_card, driving_results, model_card, mutant_results, results_readme
from marmot_hub.hub.checksums import verify_manifest, write_manifest
from marmot_hub.hub.local import REPO_TYPES, LocalHub, check_repo_id
from marmot_hub.models.index import ModelIndex

PULL_RECORD = ".marmot_pull.json"
MODEL_ENTRY = "marmot_index.json"  # a model's entry of RUN/models/index.json, so pulled models rebuild it
RESULT_FILES = ("metrics.json", "report.md", "episodes.parquet", "scores.parquet", "cost.json", "supervision.json")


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
        info = Path(folder) / "meta" / "info.json"
        if repo_type == "dataset" and info.is_file():  # lerobot finds a dataset's revision by this tag
            self.api.create_tag(repo_id, tag=json.loads(info.read_text())["codebase_version"], revision=commit.oid,
                                repo_type="dataset", exist_ok=True)
        return commit.oid, True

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
    roots = sorted(p.parent.parent for p in (run / "datasets").glob("*/meta/info.json"))
    for name in [*(r.name for r in roots), *(e["name"] for e in index), f"{run.name}-results"]:
        check_repo_id(f"{namespace}/{name}")  # every name before anything is published
    metrics = json.loads(metrics_file.read_text()) if metrics_file.is_file() else None
    episodes = pd.read_parquet(run / "episodes.parquet") if (run / "episodes.parquet").is_file() else None
    published = []

    def upload(stage: Path, repo_id: str, repo_type: str, message: str):
        write_manifest(stage)
        published.append({"repo_type": repo_type, "repo_id": repo_id,
                          **dict(zip(("revision", "new_revision"), hub.upload_folder(stage, repo_id, repo_type, message)))})

    for root in tqdm(roots, desc="publish datasets", unit="dataset"):
        with tempfile.TemporaryDirectory(prefix="marmot-publish-") as tmp:
            stage = Path(tmp) / "repo"
            shutil.copytree(root, stage, ignore=shutil.ignore_patterns("images", ".*"))
            dataset_card(root, f"{namespace}/{root.name}").save(stage / "README.md")
            upload(stage, f"{namespace}/{root.name}", "dataset", f"dataset {root.name}")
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
            upload(stage, f"{namespace}/{entry['name']}", "model", f"model {entry['name']}")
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
            upload(stage, repo_id, "dataset", f"results of {run.name}")
    return published


def pull(repo_id: str, source: str, out: Path, revision: str | None = None, repo_type: str | None = None) -> dict:
    """Fetch one repository's files into out (a new folder); a model pulled into RUN/models/<name>
    joins RUN/models/index.json, so a run can be assembled from pulls."""
    kind, where = parse_target(source)
    check_repo_id(repo_id)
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
    try:
        verify_manifest(tmp)
    except MarmotError:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    record = {"repo_id": repo_id, "repo_type": repo_type, "revision": got, "source": source}
    write_json_atomic(tmp / PULL_RECORD, record)
    if out.exists():
        out.rmdir()
    os.replace(tmp, out)
    if repo_type == "model" and (out / MODEL_ENTRY).is_file() and out.parent.name == "models":
        ModelIndex(out.parent).add(json.loads((out / MODEL_ENTRY).read_text()))
    return record
