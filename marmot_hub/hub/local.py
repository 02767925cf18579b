"""A Hub on a file system, for teams without Hub access: repositories by type and `namespace/name`,
a revision per publish, refs, history.

    PATH/{datasets,models}/NS/NAME/revisions/<revision>/...   the files of each revision
    PATH/{datasets,models}/NS/NAME/refs/main                  the newest revision
    PATH/{datasets,models}/NS/NAME/history.json               every revision, oldest first

A revision is named by the sha256 of its files (like a git tree), so publishing the same files
again changes nothing and publishing changed files adds a revision; nothing is overwritten.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from pathlib import Path

from marmot_hub.errors import MarmotError
from marmot_hub.files import write_json_atomic

REPO_TYPES = ("dataset", "model")


def folder_digest(folder: Path) -> str:
    """sha256 over the relative paths and bytes of every file below folder."""
    digest = hashlib.sha256()
    for file in sorted(p for p in Path(folder).rglob("*") if p.is_file()):
        digest.update(file.relative_to(folder).as_posix().encode() + b"\0")
        digest.update(file.read_bytes())
    return digest.hexdigest()


class LocalHub:
    def __init__(self, path: Path):
        self.path = Path(path)

    def repo(self, repo_id: str, repo_type: str) -> Path:
        if repo_type not in REPO_TYPES:
            raise MarmotError(f"repo type {repo_type!r}: expected one of {', '.join(REPO_TYPES)}")
        if repo_id.count("/") != 1 or any(part in ("", ".", "..") for part in repo_id.split("/")):
            raise MarmotError(f"repo id {repo_id!r}: expected NAMESPACE/NAME")
        return self.path / f"{repo_type}s" / repo_id

    def history(self, repo_id: str, repo_type: str) -> list[dict]:
        file = self.repo(repo_id, repo_type) / "history.json"
        return json.loads(file.read_text()) if file.is_file() else []

    def upload_folder(self, folder: Path, repo_id: str, repo_type: str, message: str = "") -> tuple[str, bool]:
        """Publish folder's files as the repository's newest revision; (revision, created)."""
        repo = self.repo(repo_id, repo_type)
        revision = folder_digest(folder)[:16]
        history = self.history(repo_id, repo_type)
        if history and history[-1]["revision"] == revision:
            return revision, False
        target = repo / "revisions" / revision
        if not target.is_dir():
            tmp = repo / "revisions" / f".tmp-{revision}-{os.getpid()}"
            shutil.rmtree(tmp, ignore_errors=True)
            shutil.copytree(folder, tmp)
            os.replace(tmp, target)
        entry = {"revision": revision, "parent": history[-1]["revision"] if history else None,
                 "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "message": message}
        write_json_atomic(repo / "history.json", [*history, entry])
        (repo / "refs").mkdir(exist_ok=True)
        tmp_ref = repo / "refs" / ".main.tmp"
        tmp_ref.write_text(revision + "\n")
        os.replace(tmp_ref, repo / "refs" / "main")
        return revision, True

    def types_of(self, repo_id: str) -> list[str]:
        return [t for t in REPO_TYPES if (self.repo(repo_id, t) / "refs" / "main").is_file()]

    def resolve(self, repo_id: str, repo_type: str, revision: str | None = None) -> tuple[Path, str]:
        """(folder, full revision) of `revision` (a revision, a unique prefix, or main / None)."""
        repo = self.repo(repo_id, repo_type)
        if not (repo / "refs" / "main").is_file():
            raise MarmotError(f"{repo}: no {repo_type} repository {repo_id!r} in the local hub {self.path}")
        if revision in (None, "main"):
            revision = (repo / "refs" / "main").read_text().strip()
        matches = [e["revision"] for e in self.history(repo_id, repo_type) if e["revision"].startswith(revision)]
        if len(set(matches)) != 1:
            known = ", ".join(e["revision"] for e in self.history(repo_id, repo_type))
            raise MarmotError(f"{repo_type} {repo_id}: revision {revision!r} {'is ambiguous' if matches else 'not found'}; revisions: {known}")
        return repo / "revisions" / matches[0], matches[0]
