"""The case-study registry: facts in one place, and extension points that need no edit of the stages."""

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

from marmot_hub.case_studies import CaseStudy, case_study_names, get_case_study, remember_case_study, run_case_study
from marmot_hub.case_studies.leorover import LeoRoverCaseStudy
from marmot_hub.errors import MarmotError
from marmot_hub.sim.environment import ENVIRONMENTAL_KINDS, environmental
from marmot_hub.sim.episode import Scenario, build_world
from marmot_hub.training.mutations import OPERATORS, Mutation, apply_mutation, operator
from marmot_hub.training.trainer import FitConfig

PACKAGE = Path(__file__).resolve().parents[1] / "marmot_hub"
LEOROVER_CODE = ("case_studies/leorover/", "models/leorover/")
OTHER_CASE_STUDIES = ("case_studies/dave2/", "models/dave2/")  # their own camera facts (160x320) may repeat the numbers
LEOROVER_FACTS = re.compile(r"\b120\b|\b160\b|10 ?FPS|leorover-dnn|circuit-[12]|train-[12]")


def test_no_leorover_constant_outside_its_case_study():
    """Camera shape, frame rate, model and circuit names live in the LeoRover code only."""
    found = []
    for file in sorted(PACKAGE.rglob("*.py")):
        if file.relative_to(PACKAGE).as_posix().startswith(LEOROVER_CODE + OTHER_CASE_STUDIES):
            continue
        found += [f"{file.relative_to(PACKAGE)}:{n}: {line.strip()}" for n, line in enumerate(file.read_text().splitlines(), 1)
                  if LEOROVER_FACTS.search(line)]
    assert not found, "\n".join(found)


def test_leorover_facts_in_seconds_and_frames():
    case = get_case_study("leorover")
    assert case_study_names() == ["dave2", "leorover"] and case.name == "leorover"
    assert (case.fps, case.image_shape, case.steering_index) == (10, (120, 160, 3), 1)
    assert case.anomaly_onset_frame == 200 and case.reaction_frames == tuple(range(0, 101, 10))
    assert case.world.dt == 0.1 and case.world.camera.width == 160
    assert case.presets == ["paper", "quick", "smoke"] and case.preset_file("smoke").is_file()
    assert all(case.recipe_file(f).is_file() for f in ("driving", "ensemble", "mcdropout", "mutants", "selforacle"))
    with pytest.raises(MarmotError, match="unknown case study 'dave9'; valid: dave2, leorover"):
        get_case_study("dave9")


def test_a_case_study_is_a_registry_entry(tmp_path):
    """A new case study: a registered subclass; every stage then finds it by name."""

    @CaseStudy.register_subclass("slow-rover")
    @dataclass
    class SlowRover(LeoRoverCaseStudy):
        fps: int = 5

    try:
        case = get_case_study("slow-rover")
        assert "slow-rover" in case_study_names() and case.anomaly_onset_frame == 100
        assert case.reaction_frames == tuple(range(0, 51, 5)) and case.world.dt == 0.2
        assert case.presets == []  # its presets would ship beside its own module (tests/presets/)
        assert run_case_study(tmp_path, "slow-rover").name == "slow-rover" and not (tmp_path / "run.json").exists()
        remember_case_study(tmp_path, case)  # as the recording stages do
        assert run_case_study(tmp_path).name == "slow-rover"  # remembered in RUN/run.json
        with pytest.raises(MarmotError, match="a slow-rover run; it cannot take --case-study leorover"):
            run_case_study(tmp_path, "leorover")
    finally:
        CaseStudy._choice_registry.pop("slow-rover")


def test_an_environmental_kind_is_a_registry_entry():
    """A new environmental anomaly: one registered function editing the floor."""

    @environmental("puddle", length=lambda intensity: 0.5)
    def puddle(anomaly, placement, floor):
        floor.light[...] *= 1 - 0.5 * anomaly.intensity

    try:
        world = get_case_study("leorover").world
        anomaly = world.parse_anomaly("puddle:1.0:0.3")
        circuit, plain = build_world(Scenario("circuit-1"), world)
        _, wet = build_world(Scenario("circuit-1", environment=(anomaly,)), world)
        pose = circuit.pose_at(0.3 * circuit.length)
        assert wet.clean(pose).mean() < 0.6 * plain.clean(pose).mean() and anomaly.length == 0.5
    finally:
        ENVIRONMENTAL_KINDS.pop("puddle")


def test_a_mutation_operator_is_a_registry_entry():
    """A new DeepCrime operator: one registered function of (parameter, inputs, labels, fit, rng)."""

    @operator("HBS", parameter="count", weak=64, strong=1024)  # the mutant search bisects 64..1024
    def change_batch_size(size, inputs, labels, fit, rng, steering):
        return inputs, labels, FitConfig(**{**vars(fit), "batch_size": int(size)})

    try:
        inputs, labels = torch.zeros((4, 1, 2, 2), dtype=torch.uint8), torch.zeros((4, 2))
        _, _, fit = apply_mutation(Mutation("HBS", 8), inputs, labels, FitConfig(), np.random.default_rng(0), 1)
        assert fit.batch_size == 8 and Mutation("HBS", 8).slug == "hbs-8"
        with pytest.raises(MarmotError, match="mutation HBS: parameter is an integer >= 1, got 0.5"):
            Mutation("HBS", 0.5)
    finally:
        OPERATORS.pop("HBS")
