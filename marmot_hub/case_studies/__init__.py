"""Case studies: one registered, typed config per vehicle and its world (paper §4.1).

In the spirit of lerobot's `envs/configs.py` (`EnvConfig`, a `draccus.ChoiceRegistry`): each case
study is a dataclass registered under its name, holding everything a stage needs to know about it
(frame rate, camera image, actions, driving-model family and its original model, tracks, anomaly
kinds, the world to simulate, the evaluation protocol and its time constants in seconds, presets,
recipes and card templates shipped as package data). Stages take the case study from the run
(`run_case_study`), never from a module constant.
"""

from __future__ import annotations

import abc
import importlib
import json
import pkgutil
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import draccus

from marmot_hub.errors import MarmotError, unknown

RUN_FILE = "run.json"  # RUN/run.json: which case study a run belongs to
DEFAULT = "leorover"


@dataclass
class CaseStudy(draccus.ChoiceRegistry, abc.ABC):
    title: str = ""  # one line for cards and listings
    fps: int = 0
    image_shape: tuple[int, int, int] = (0, 0, 3)  # camera frame (H, W, 3), uint8 RGB
    action_names: tuple[str, ...] = ()
    steering: str = ""  # the action the monitors watch (SPEC §9)
    driving_model: str = ""  # the original driving model's name in RUN/models
    training_tracks: tuple[str, ...] = ()
    evaluation_tracks: tuple[str, ...] = ()
    protocol: str = "per_recording"  # SPEC §10
    anomaly_onset_s: float = 20.0  # external anomalies start here (paper §4.2)
    reaction_window_s: tuple[float, float] = (0.0, 10.0)  # RQ4: alarms this long before the OOB frame
    reaction_step_s: float = 1.0
    task: str = ""  # the LeRobot task string of every recorded frame
    side_cameras: bool = False  # training recordings hold left and right cameras too (Udacity's)
    drives_udacity_simulator: bool = False  # `marmot serve` drives the Udacity simulator with its models

    @property
    def name(self) -> str:
        return self.get_choice_name(type(self))

    def frames(self, seconds: float) -> int:
        """A duration in frames at the case study's rate."""
        return int(round(seconds * self.fps))

    @property
    def steering_index(self) -> int:
        return self.action_names.index(self.steering)

    @property
    def anomaly_onset_frame(self) -> int:
        return self.frames(self.anomaly_onset_s)

    @property
    def reaction_frames(self) -> tuple[int, ...]:
        lo, hi = (self.frames(s) for s in self.reaction_window_s)
        return tuple(range(lo, hi + 1, self.frames(self.reaction_step_s)))

    @property
    @abc.abstractmethod
    def world(self):
        """The simulator: builds scenarios, drives episodes, validates track and anomaly names."""

    @property
    @abc.abstractmethod
    def anomaly_kinds(self) -> dict[str, tuple[str, ...]]:
        """Anomaly kinds by evaluation group."""

    @property
    def evaluation_groups(self) -> tuple[str, ...]:
        """The anomaly groups its evaluation reports: its anomaly kinds' and the mutants'."""
        return (*self.anomaly_kinds, "internal")

    @abc.abstractmethod
    def driving_config(self, **changes):
        """The driving-model family's config (with `dropout`/`mc_dropout` changed for MC Dropout)."""

    @abc.abstractmethod
    def autoencoder_config(self, kind: str):
        """A SelfOracle autoencoder's config on this case study's frames."""

    def _resource(self, folder: str) -> Path:
        """A folder of package data beside the case study's module (importlib.resources)."""
        return Path(str(resources.files(type(self).__module__).joinpath(folder)))

    @property
    def presets(self) -> list[str]:
        return sorted(p.stem for p in self._resource("presets").glob("*.yaml"))

    def preset_file(self, name: str) -> Path:
        """A preset by name (shipped with the case study) or by path to a YAML file."""
        path = Path(name) if name.endswith((".yaml", ".yml")) else self._resource("presets") / f"{name}.yaml"
        if not path.is_file():
            raise MarmotError(f"unknown preset {name!r} of case study {self.name}; valid: "
                              f"{', '.join(self.presets) or '(none yet)'} or a path to a .yaml file")
        return path

    def recipe_file(self, family: str) -> Path:
        """The training recipe of a model family (one section per preset)."""
        return self._resource("recipes") / f"{family}.yaml"

    def card_template(self, architecture: str) -> Path:
        """The model-card template of an architecture."""
        return self._resource("cards") / f"{architecture}.md"

    def features(self, state_names: list[str], side_cameras: bool = False) -> dict:
        """The explicit LeRobot feature dict of a recording (SPEC §6); training recordings of a case
        study with `side_cameras` also hold its left and right cameras."""
        image = {"dtype": "image", "shape": tuple(self.image_shape), "names": ["height", "width", "channel"]}
        return {
            "observation.images.front": image,
            **({"observation.images.left": image, "observation.images.right": image} if side_cameras else {}),
            "observation.state": {"dtype": "float32", "shape": (len(state_names),), "names": list(state_names)},
            "action": {"dtype": "float32", "shape": (len(self.action_names),), "names": list(self.action_names)},
            "anomaly": {"dtype": "bool", "shape": (1,), "names": None},
            "oob": {"dtype": "bool", "shape": (1,), "names": None},
        }

    def paper_tables(self) -> list[dict]:
        """The paper's result tables of this case study (package data `paper_tables.yaml`), for the
        report to print beside a run's; [] where none is shipped."""
        import yaml

        path = self._resource(".") / "paper_tables.yaml"
        return yaml.safe_load(path.read_text()) if path.is_file() else []

    def paper_severities(self, kind: str, role: str) -> tuple[int, ...]:
        """The severities the paper drove a corruption at for a set (misbehaving / non_misbehaving);
        () where the paper has none."""
        return ()

    def describe(self) -> dict:
        """What `marmot case-studies --json` lists."""
        return {"name": self.name, "title": self.title, "fps": self.fps, "image_shape": list(self.image_shape),
                "action_names": list(self.action_names), "steering": self.steering,
                "driving_model": self.driving_model, "training_tracks": list(self.training_tracks),
                "evaluation_tracks": list(self.evaluation_tracks), "anomalies": {g: list(k) for g, k in self.anomaly_kinds.items()},
                "protocol": self.protocol, "anomaly_onset_s": self.anomaly_onset_s,
                "reaction_window_s": list(self.reaction_window_s), "presets": self.presets}


def case_study_names() -> list[str]:
    return list(CaseStudy.get_known_choices())


def get_case_study(name: str) -> CaseStudy:
    """The registered case study `name`, or an error naming the valid ones."""
    if name not in CaseStudy.get_known_choices():
        raise unknown("case study", name, case_study_names())
    return CaseStudy.get_choice_class(name)()


def _recorded(run: Path) -> set[str]:
    """Case studies named by the annotations of a run's datasets."""
    from marmot_hub.datasets import read_episodes

    return {a.get("case_study", DEFAULT) for root in sorted(Path(run).glob("datasets/*/meta/info.json"))
            for a in read_episodes(root.parent.parent)}


def run_case_study(run: Path, requested: str | None = None) -> CaseStudy:
    """The case study of a run: RUN/run.json, else its datasets' annotations, else `requested`
    (default leorover). A request that contradicts the run is an error."""
    run = Path(run)
    file = run / RUN_FILE
    if file.is_file():
        try:
            found = {json.loads(file.read_text())["case_study"]}
        except (ValueError, KeyError, TypeError):
            raise MarmotError(f"{file}: corrupt run file (expected JSON with a 'case_study' field)") from None
    else:
        found = _recorded(run)
    if len(found) > 1:
        raise MarmotError(f"{run / 'datasets'}: datasets of several case studies ({', '.join(sorted(found))}) in one run")
    name = next(iter(found), requested or DEFAULT)
    if requested and requested != name:
        raise MarmotError(f"{run}: a {name} run; it cannot take --case-study {requested}")
    return get_case_study(name)


def remember_case_study(run: Path, case: CaseStudy) -> None:
    """Write RUN/run.json where it is missing: what the stages that create a run's contents do."""
    from marmot_hub.files import write_json_atomic

    file = Path(run) / RUN_FILE
    if not file.is_file():
        Path(run).mkdir(parents=True, exist_ok=True)
        write_json_atomic(file, {"case_study": case.name})


for _package in pkgutil.iter_modules(__path__):  # every case-study package below registers itself on import
    importlib.import_module(f"{__name__}.{_package.name}")

__all__ = ["CaseStudy", "case_study_names", "get_case_study", "remember_case_study", "run_case_study"]
