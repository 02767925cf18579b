"""The sha256 of every file of a published revision, listed in the revision itself
(`marmot_checksums.json`), so that a pulled copy can be checked against what was published."""

from __future__ import annotations

import json
from pathlib import Path

from marmot_hub.errors import CorruptFile
from marmot_hub.files import sha256_file, write_json_atomic

MANIFEST = "marmot_checksums.json"


def _listed_files(folder: Path) -> list[str]:
    """Relative paths of the files a revision is made of: not the manifest, nothing hidden (the
    pull record, the Hub client's .cache)."""
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()
                  and p.name != MANIFEST and not any(part.startswith(".") for part in p.relative_to(folder).parts))


def _plain(name: str) -> bool:
    parts = name.split("/")
    return "\0" not in name and "\\" not in name and not name.startswith("/") and all(p not in ("", ".", "..") for p in parts)


def write_manifest(folder: Path) -> None:
    """List every file of a folder about to be published with its sha256."""
    folder = Path(folder)
    write_json_atomic(folder / MANIFEST, {"sha256": {f: sha256_file(folder / f) for f in _listed_files(folder)}})


def verify_manifest(folder: Path) -> int:
    """Number of files checked; CorruptFile naming the first file missing, extra or changed."""
    folder, file = Path(folder), Path(folder) / MANIFEST
    try:
        listed = json.loads(file.read_text())["sha256"]
    except FileNotFoundError:
        raise CorruptFile(f"{file}: missing; the revision lists no checksums to verify") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CorruptFile(f"{file}: unreadable checksums ({exc})") from None
    if not isinstance(listed, dict):
        raise CorruptFile(f"{file}: 'sha256' must map file names to hex digests")
    if not all(isinstance(n, str) and _plain(n) for n in listed):
        raise CorruptFile(f"{file}: lists a path that is not plainly inside the revision")
    present = _listed_files(folder)
    for name in present:
        if name not in listed:
            raise CorruptFile(f"{folder / name}: not among the files its revision lists in {MANIFEST}")
    for name, digest in listed.items():
        if not (folder / name).is_file():
            raise CorruptFile(f"{folder / name}: listed in {MANIFEST} but missing")
        if sha256_file(folder / name) != digest:
            raise CorruptFile(f"{folder / name}: sha256 differs from its revision's {MANIFEST} (changed or truncated)")
    return len(listed)
