"""Small file helpers shared by the stages."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
from pathlib import Path

from marmot_hub.faults import failpoint


def write_json_atomic(path: Path, obj) -> None:
    """Readers see the old file or the new one, never half of it (temp file, then rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj, indent=2))
    failpoint("json-write")
    os.replace(tmp, path)


def write_parquet_atomic(table, path: Path) -> None:
    """A pandas table as parquet, atomically like write_json_atomic."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    table.to_parquet(tmp, index=False)
    failpoint("parquet-write")
    os.replace(tmp, path)


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes, read in blocks."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


RUN_LOCK = ".lock"  # a run's lock: `marmot benchmark` holds it alone, supervisors share it


@contextlib.contextmanager
def locked(lock_file: Path, busy: str | None = None, shared: bool = False):
    """Hold a lock on lock_file across processes (released if the holder dies): exclusive, or
    `shared` with other shared holders. Waits for it, or, given `busy`, raises MarmotError(busy)
    at once where another process holds it the other way."""
    from marmot_hub.errors import MarmotError

    Path(lock_file).parent.mkdir(parents=True, exist_ok=True)
    with open(lock_file, "a") as lock:
        try:
            fcntl.flock(lock, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | (fcntl.LOCK_NB if busy else 0))
        except BlockingIOError:
            raise MarmotError(busy) from None
        yield
