"""RUN/models/index.json (SPEC §5): the one reader and writer of a run's model list.

Every entry: name, role (driving, mutant, ensemble_member, mcdropout, autoencoder),
architecture, kind, operator, parameter, mutant_set, seed, belongs_to (the driving model or
mutant configuration a model serves) and its training figures."""

from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

from marmot_hub.errors import MarmotError
from marmot_hub.files import write_json_atomic

INDEX = "index.json"


class ModelIndex:
    def __init__(self, models: Path):
        self.models = Path(models)
        self.file = self.models / INDEX

    def exists(self) -> bool:
        return self.file.is_file()

    @cached_property
    def entries(self) -> list[dict]:
        """The entries in training order, read once; a clear error where there is no (readable) index."""
        try:
            entries = json.loads(self.file.read_text())
        except FileNotFoundError:
            raise MarmotError(f"{self.file}: no model index (run `marmot train --out {self.models.parent}` first)") from None
        except (OSError, ValueError) as exc:
            raise MarmotError(f"{self.file}: unreadable model index ({exc})") from None
        if not isinstance(entries, list) or not all(isinstance(e, dict) and isinstance(e.get("name"), str) for e in entries):
            raise MarmotError(f"{self.file}: corrupt model index (expected a list of entries with a 'name')")
        return entries

    def check(self) -> list[dict]:
        """The entries, after loading each model once (config, architecture, weights' names, shapes
        and dtypes): what a stage does before it writes anything."""
        from marmot_hub.models.hub import load_model

        for e in self.entries:
            if not isinstance(e.get("role"), str) or not e["name"] or e["name"] in (".", "..") or "/" in e["name"]:
                raise MarmotError(f"{self.file}: entry {e['name']!r} needs a plain folder name and a 'role'")
            if not (self.models / e["name"]).is_dir():
                raise MarmotError(f"{self.file}: names model {e['name']!r}, but {self.models / e['name']} is missing")
            load_model(self.models / e["name"])
        return self.entries

    def entry(self, name: str) -> dict:
        for e in self.entries:
            if e["name"] == name:
                return e
        raise MarmotError(f"{self.file}: no model named {name!r}")

    def names(self, role: str, belongs_to: str | None = None, **fields) -> list[str]:
        """Models with that role (serving `belongs_to`, and with the given field values)."""
        return [e["name"] for e in self.entries if e.get("role") == role
                and (belongs_to is None or e.get("belongs_to") == belongs_to)
                and all(e.get(k) == v for k, v in fields.items())]

    @property
    def driving_model(self) -> str:
        """The original driving model of the run (role `driving`)."""
        names = self.names("driving")
        if len(names) != 1:
            raise MarmotError(f"{self.file}: expected one model of role 'driving', found {len(names)}")
        return names[0]

    def write(self, entries: list[dict]) -> None:
        self.models.mkdir(parents=True, exist_ok=True)
        write_json_atomic(self.file, entries)
        self.entries = list(entries)

    def add(self, entry: dict) -> None:
        """Add or replace one entry (a pulled model joining the run)."""
        current = self.entries if self.exists() else []
        self.write([*(e for e in current if e["name"] != entry["name"]), entry])
