"""A Hub on a file system, for teams without Hub access: repositories by type and `namespace/name`,
a revision per publish, refs, history.

    PATH/{datasets,models}/NS/NAME/revisions/<revision>/...   the files of each revision
    PATH/{datasets,models}/NS/NAME/refs/main                  the newest revision
    PATH/{datasets,models}/NS/NAME/history.json               every revision, oldest first

A revision is named by the sha256 of its files (like a git tree), so publishing the same files
again changes nothing and publishing changed files adds a revision; nothing is overwritten. A
revision's folder appears whole (copied under a hidden name, then renamed) before history.json and
refs/main name it, each replaced atomically, one publisher at a time per repository (a file lock):
a publish killed at any point leaves the previous revision current and no half revision visible.
A revision is checked against its name before it is handed out.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import time
from pathlib import Path

from marmot_hub.errors import CorruptFile, MarmotError
from marmot_hub.files import locked, write_json_atomic

REPO_TYPES = ("dataset", "model")
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,95}")  # the Hugging Face Hub's rule for each part of a repo id
REVISION = re.compile(r"[0-9a-f]{1,64}")


def check_repo_id(repo_id: object) -> str:
    """NAMESPACE/NAME with plain parts (no separators, `..`, NUL, at most 96 characters each)."""
    parts = repo_id.split("/") if isinstance(repo_id, str) else []
    if len(parts) != 2 or not all(NAME.fullmatch(p) and ".." not in p for p in parts):
        raise MarmotError(f"repo id {str(repo_id)[:100]!r}: expected NAMESPACE/NAME, each part letters, digits, "
                          "'-', '_' or '.' (no '..'), at most 96 characters")
    return repo_id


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
        return self.path / f"{repo_type}s" / check_repo_id(repo_id)

    def history(self, repo_id: str, repo_type: str) -> list[dict]:
        file = self.repo(repo_id, repo_type) / "history.json"
        return json.loads(file.read_text()) if file.is_file() else []

    def _current(self, repo: Path) -> str | None:
        ref = repo / "refs" / "main"
        return ref.read_text().strip() if ref.is_file() else None

    def upload_folder(self, folder: Path, repo_id: str, repo_type: str, message: str = "") -> tuple[str, bool]:
        """Publish folder's files as the repository's newest revision; (revision, created)."""
        repo = self.repo(repo_id, repo_type)
        revision = folder_digest(folder)[:16]
        with locked(repo / ".lock"):  # one publisher at a time per repository
            if self._current(repo) == revision:
                return revision, False
            target = repo / "revisions" / revision
            if not target.is_dir():
                tmp = repo / "revisions" / f".tmp-{revision}-{os.getpid()}"
                shutil.rmtree(tmp, ignore_errors=True)
                shutil.copytree(folder, tmp)
                os.replace(tmp, target)
            history = self.history(repo_id, repo_type)
            if not history or history[-1]["revision"] != revision:  # else a publish died before its ref
                entry = {"revision": revision, "parent": self._current(repo),
                         "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "message": message}
                write_json_atomic(repo / "history.json", [*history, entry])
            (repo / "refs").mkdir(exist_ok=True)
            tmp_ref = repo / "refs" / f".main.tmp-{os.getpid()}"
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
            revision = self._current(repo)
        if not (isinstance(revision, str) and REVISION.fullmatch(revision)):
            raise MarmotError(f"{repo_type} {repo_id}: revision {str(revision)[:80]!r}: expected main or hex digits of a revision")
        matches = [e["revision"] for e in self.history(repo_id, repo_type) if e["revision"].startswith(revision)]
        if len(set(matches)) != 1:
            known = ", ".join(e["revision"] for e in self.history(repo_id, repo_type))
            raise MarmotError(f"{repo_type} {repo_id}: revision {revision!r} {'is ambiguous' if matches else 'not found'}; revisions: {known}")
        folder = repo / "revisions" / matches[0]
        if not folder.is_dir() or folder_digest(folder)[:16] != matches[0]:
            raise CorruptFile(f"{folder}: its files are not those of revision {matches[0]} (changed in the hub?)")
        return folder, matches[0]
