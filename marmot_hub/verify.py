"""`marmot verify DIR`: check a run, a dataset or model folder, or a pulled repository against
what it claims to be, changing nothing: the checks every reader makes, done all at once."""

from __future__ import annotations

from pathlib import Path

from marmot_hub.datasets import check_dataset
from marmot_hub.errors import MarmotError
from marmot_hub.evaluation import EPISODE_COLUMNS, SCORE_COLUMNS, read_result_table
from marmot_hub.hub.checksums import MANIFEST, verify_manifest
from marmot_hub.models import ModelIndex, load_model


def verify(path: Path) -> dict:
    """What was checked (counts); a MarmotError naming the first file that fails."""
    path = Path(path)
    if not path.is_dir():
        raise MarmotError(f"{path}: no such folder")
    checked = {"path": str(path), "checksummed_files": 0, "datasets": 0, "models": 0, "tables": 0}
    if (path / MANIFEST).is_file():
        checked["checksummed_files"] = verify_manifest(path)
    datasets = [path] if (path / "meta" / "info.json").is_file() else \
        sorted(p.parent.parent for p in path.glob("datasets/*/meta/info.json"))
    for root in datasets:
        check_dataset(root)
    index = ModelIndex(path / "models")
    models = [path] if (path / "config.json").is_file() else \
        [path / "models" / e["name"] for e in index.check()] if index.exists() else []
    for folder in models:
        load_model(folder)
    tables = [(path / name, columns) for name, columns in (("episodes.parquet", EPISODE_COLUMNS), ("scores.parquet", SCORE_COLUMNS))
              if (path / name).is_file()]
    for file, columns in tables:
        read_result_table(file, columns)
    checked.update(datasets=len(datasets), models=len(models), tables=len(tables))
    if not any(checked[k] for k in ("checksummed_files", "datasets", "models", "tables")):
        raise MarmotError(f"{path}: neither a run, a dataset, a model nor a pulled repository")
    return checked
