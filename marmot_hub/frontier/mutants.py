"""`marmot mutate`: DeepCrime's search for the weakest killable parameter of each operator.

For each operator whose recipe parameter is `auto`, a bisection over the operator's range trains
`models_per_config` seeds of a configuration (into RUN/models, reused by the evaluation) and
drives each on seeded laps of every evaluation circuit; the configuration is *killed* when its OOB
laps are significantly more than the original model's on the same laps (one-sided Fisher exact
test, alpha 0.05). The weakest killed configuration joins the misbehaving set, the strongest one
probed and not killed the non-misbehaving set; their MC-dropout counterparts are trained after.
Each configuration also gets its steering correlation with the original model on the original's
nominal probe frames of the first circuit (a mutant that answers the same whatever it sees
correlates ~0) and its median frames to OOB. A mutant must stay responsive, degraded but still
driving like the paper's: a weakest killed configuration correlating below RESPONSIVE has
collapsed and joins no set (its probe stays in calibration.json).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Iterator

import numpy as np
from tqdm import tqdm

from marmot_hub.executor import SERIAL, Executor, Task
from marmot_hub.frontier.probes import CalibrationFile, kill_decided, probe_record, probe_seed, sample_laps
from marmot_hub.frontier.search import ALPHA, Bisection, killed
from marmot_hub.models import shared_model
from marmot_hub.sim.drivers import frame_by_frame

ORIGINAL = "original"
RESPONSIVE = 0.5  # the least steering correlation with the original of a configuration in the misbehaving set


@dataclass
class MutantSearchConfig:
    """How hard the mutant search looks."""

    laps: int = 2  # seeded laps per seed model and evaluation circuit
    steps: int = 3  # bisection steps after the two ends


def _search_key(operator: str) -> str:
    return f"mutant:{operator}"


class MutantProber:
    """Drives a run's models on the probe laps shared by the original and every mutant."""

    def __init__(self, run: Path, evaluation, case, laps: int, seed: int, executor: Executor):
        from marmot_hub.models import ModelIndex

        self.run, self.evaluation, self.case, self.laps, self.seed = Path(run), evaluation, case, laps, seed
        self.executor = executor
        self.original = ModelIndex(self.run / "models").driving_model
        self.frames: list[np.ndarray] = []  # the original's probe frames on the first circuit

    def laps_of(self, names: list[str]) -> list[tuple[str, str, int]]:
        """(model, circuit, lap) in driving order: every model takes its turn on every circuit."""
        return [(name, circuit, lap) for lap in range(self.laps) for circuit in self.evaluation.circuits for name in names]

    def drive(self, turns: list[tuple[str, str, int]], keep_frames: bool = False) -> Iterator[int | None]:
        """The OOB frames of the turns' laps, in order, driven through the executor."""
        tasks = [Task(f"{name}@{circuit}/{lap}", drive_mutant_lap,
                      (self.case.name, str(self.run / "models"), self.evaluation, name, circuit,
                       probe_seed(self.seed, f"mutant:{circuit}", lap), keep_frames and circuit == self.evaluation.circuits[0]))
                 for name, circuit, lap in turns]
        for oob_frame, frames in self.executor.map(tasks):
            if frames is not None:
                self.frames.append(frames)
            yield oob_frame

    @cached_property
    def reference(self) -> tuple[np.ndarray, np.ndarray]:
        """The original's nominal probe frames of the first circuit and its steering on them."""
        frames = np.concatenate(self.frames)
        original = shared_model(self.run / "models" / self.original)
        return frames, original.predict(frames)[:, original.steering_index]

    def steering_correlation(self, names: list[str]) -> float:
        """Mean over the configuration's models of the Pearson correlation of their steering with
        the original's on the original's nominal probe frames."""
        frames, reference = self.reference
        values = []
        for name in names:
            model = shared_model(self.run / "models" / name)
            steering = model.predict(frames)[:, model.steering_index]
            values.append(0.0 if steering.std() < 1e-9 else float(np.corrcoef(reference, steering)[0, 1]))
        return round(float(np.mean(values)), 4)


def drive_mutant_lap(case_name: str, models: str, evaluation, name: str, circuit: str, lap_seed: int, keep_frames: bool):
    """One probe lap of a run's model (a task): (its OOB frame, its frames where asked for)."""
    from marmot_hub.case_studies import get_case_study
    from marmot_hub.record import Drive

    world, model = get_case_study(case_name).world, shared_model(Path(models) / name)
    scenario = world.evaluation_scenario(evaluation, Drive("internal", circuit, name), np.random.default_rng(lap_seed))
    episode = world.run_episode(scenario, world.model_driver(frame_by_frame(model)), lap_seed)
    return episode.oob_frame, episode.frames["image"] if keep_frames else None


def search_mutants(run: Path, preset: str, evaluation, case, seed: int = 0, executor: Executor = SERIAL) -> list[dict]:
    """The mutant search of every `auto` operator of the case study's preset; RUN/calibration.json
    gets its probes and results, RUN/models the configurations it trained (chosen ones with their set)."""
    from marmot_hub.models import ModelIndex
    from marmot_hub.training.mutations import AUTO, OPERATORS, Mutation
    from marmot_hub.training.recipes import load_recipe
    from marmot_hub.training.zoo import mutant_specs, release_training_set, train_models

    recipe, mcdropout = load_recipe("mutants", preset, case), load_recipe("mcdropout", preset, case)
    wanted = {role: {m.operator for m in getattr(recipe, role) if m.parameter == AUTO} for role in ("misbehaving", "non_misbehaving")}
    operators = [op for op in OPERATORS if op in wanted["misbehaving"] | wanted["non_misbehaving"]]
    if not operators:
        return []
    cfg: MutantSearchConfig = recipe.search
    file, prober = CalibrationFile(run), MutantProber(run, evaluation, case, cfg.laps, seed, executor)
    total = len(prober.laps_of(list(range(recipe.models_per_config))))

    # the original's laps (as many as a configuration's): the reference of every kill test, and its frames
    outcomes = list(prober.drive([(prober.original, circuit, lap) for _, circuit, lap in
                                  prober.laps_of([ORIGINAL] * recipe.models_per_config)], keep_frames=True))
    reference = probe_record(_search_key(ORIGINAL), 0, outcomes)
    file.add_probe(reference)
    results = []
    for op in tqdm(operators, desc="mutant search", unit="operator"):
        key, probes = _search_key(op), file.probes(_search_key(op))
        operator = OPERATORS[op]

        def kill(value: float, op=op, key=key, probes=probes) -> bool:
            mutation = Mutation(op, value)
            specs = mutant_specs(mutation, None, recipe, case)
            if value not in probes:
                train_models(specs, preset, run, case, desc=f"mutant {mutation.slug}", executor=executor)
                outcomes = sample_laps(prober.drive(prober.laps_of([s.name for s in specs])), total,
                                       kill_decided(total, reference["oob"], reference["laps"], ALPHA))
                is_killed, p = killed(sum(o is not None for o in outcomes), len(outcomes), reference["oob"], reference["laps"])
                probes[value] = probe_record(key, value, outcomes, killed=is_killed, p_value=round(p, 6),
                                             models=[s.name for s in specs],
                                             steering_correlation=prober.steering_correlation([s.name for s in specs]))
                file.add_probe(probes[value])
            return probes[value]["killed"]

        weak = operator.weak if operator.weak is not None else max(1, recipe.fit.epochs - 1)
        integer = operator.parameter == "count"
        killed_at, spared_at = Bisection(kill, weak, operator.strong, cfg.steps, log=operator.log, integer=integer).run()
        killed_at = responsive(op, killed_at, probes)
        for role, value in (("misbehaving", killed_at), ("non_misbehaving", spared_at)):
            if value is not None and op in wanted[role]:
                results.append(_result(op, role, value, probes[value], reference))
    index = ModelIndex(Path(run) / "models")
    chosen = {(r["operator"], r["parameter"]): r["role"] for r in results}
    probed = {(op, value) for op in operators for value in file.probes(_search_key(op))}

    def mutant_set(entry: dict) -> str | None:  # a probed configuration no longer chosen (a search redone) leaves its set
        key = (entry["operator"], entry["parameter"])
        return chosen.get(key, None if key in probed else entry["mutant_set"])

    index.write([{**e, "mutant_set": mutant_set(e)} if e["role"] == "mutant" else e for e in index.entries])
    if recipe.mcdropout:
        specs = [s for r in results for s in mutant_specs(Mutation(r["operator"], r["parameter"]), r["role"], recipe, case,
                                                           seeds=False, mcdropout=mcdropout)]
        train_models(specs, preset, run, case, desc="mutant mc-dropout", executor=executor)
    file.update(mutants=results, responsive_correlation=RESPONSIVE)
    release_training_set()
    for probes in (file.probes(_search_key(op)) for op in operators):
        for probe in probes.values():
            _note_in_cards(Path(run) / "models", probe, chosen.get((probe["search"].split(":")[1], probe["value"])))
    return results


def responsive(op: str, killed_at: float | None, probes: dict[float, dict]) -> float | None:
    """The weakest killed parameter where its configuration still drives (steering correlation with
    the original >= RESPONSIVE); None, saying so, where it has collapsed."""
    if killed_at is not None and (correlation := probes[killed_at]["steering_correlation"]) < RESPONSIVE:
        tqdm.write(f"mutant search {op}: {killed_at:g} is killed but has collapsed (steering correlation "
                   f"{correlation:.2f} < {RESPONSIVE}); no {op} configuration joins the misbehaving set")
        return None
    return killed_at


def _note_in_cards(models: Path, probe: dict, role: str | None) -> None:
    """Add what the search measured of a configuration to its models' cards (replacing an earlier note)."""
    from huggingface_hub import ModelCard

    marker = "## Mutant search"
    note = "\n".join([marker, "", f"Probed by `marmot mutate` (DeepCrime bisection): {probe['oob']} of {probe['laps']} seeded laps "
                       f"out of bounds, p = {probe['p_value']:.3g} against the original (one-sided Fisher exact test), "
                       f"{'killed' if probe['killed'] else 'not killed'}; steering correlation with the original "
                       f"{probe['steering_correlation']:.2f}; frames to OOB {probe['oob_frames'] or 'none'}. "
                       + (f"Chosen for the **{role.replace('_', '-')}** set." if role else "Not chosen for the evaluation."), ""])
    for name in probe["models"] + [probe["models"][0].rsplit("-", 1)[0] + "-mcdropout"]:
        path = models / name / "README.md"
        if path.is_file():
            card = ModelCard.load(path)
            card.text = card.text.split(marker)[0].rstrip() + "\n\n" + note
            tmp = path.with_name(".README.md.tmp")
            card.save(tmp)
            tmp.replace(path)


def _result(op: str, role: str, value: float, probe: dict, reference: dict) -> dict:
    frames = probe["oob_frames"]
    return {"operator": op, "parameter": value, "role": role, "killed": probe["killed"], "p_value": probe["p_value"],
            "oob_rate": probe["oob_rate"], "original_oob_rate": reference["oob_rate"], "laps": probe["laps"],
            "steering_correlation": probe["steering_correlation"],
            "median_frames_to_oob": float(np.median(frames)) if frames else None, "seeds": len(probe["models"]),
            "models": probe["models"]}
