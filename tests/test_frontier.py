"""The frontier search's statistics: the exact test, bisection on a monotone toy, caps."""

from dataclasses import replace
from math import comb

import numpy as np
import pytest

from marmot_hub.errors import MarmotError
from marmot_hub.frontier import Bisection, frontier_intensities, killed, one_sided_fisher
from marmot_hub.record import Drive, EvaluationRecording


def test_fisher_against_hand_computed_tails():
    # 3 of 3 mutant laps OOB, 0 of 3 original: only one table is as extreme, 1 / C(6, 3)
    assert one_sided_fisher(3, 3, 0, 3) == pytest.approx(1 / 20)
    # 0 OOB on either side: nothing to explain, p = 1
    assert one_sided_fisher(0, 5, 0, 5) == 1.0
    # 4 of 10 vs 0 of 10: P(X >= 4), X ~ Hypergeom(20 laps, 4 OOB, 10 drawn) = C(4,4) C(16,6) / C(20,10)
    assert one_sided_fisher(4, 10, 0, 10) == pytest.approx(comb(16, 6) / comb(20, 10))
    with pytest.raises(ValueError, match="6 OOB laps out of 5"):
        one_sided_fisher(6, 5, 0, 5)


def test_killed_needs_significance_not_just_more_failures():
    assert killed(4, 4, 0, 4) == (True, pytest.approx(1 / 70))
    assert killed(2, 4, 0, 4)[0] is False  # p = 3/14: more failures, but not significantly
    assert killed(10, 10, 3, 10)[0] is True and killed(4, 10, 3, 10)[0] is False


def test_bisection_finds_the_weakest_value_of_a_monotone_toy():
    calls = []

    def fails(x):
        calls.append(x)
        return x >= 0.37

    search = Bisection(fails, weak=0.0, strong=1.0, steps=6)
    weakest, strongest_not = search.run()
    assert strongest_not < 0.37 <= weakest and weakest - strongest_not == pytest.approx(1 / 64, abs=2e-3)  # 3 digits
    assert len(calls) == len(set(calls)) == 7  # the strong end, then one probe per step (a probe above the weak end failed)
    assert search.run() == (weakest, strongest_not) and len(calls) == 7  # probes are remembered
    calls.clear()
    assert Bisection(fails, weak=0.4, strong=1.0, steps=2).run() == (0.4, None) and calls == [1.0, 0.7, 0.55, 0.4]


def test_bisection_on_a_log_scale_and_at_the_caps():
    weakest, below = Bisection(lambda lr: lr >= 3e-3, weak=1e-4, strong=1e-1, steps=8, log=True).run()
    assert below < 3e-3 <= weakest and weakest / below < 1.05
    assert Bisection(lambda x: False, weak=0, strong=5).run() == (None, 5)  # never fails up to its cap
    assert Bisection(lambda x: True, weak=0, strong=5).run() == (0, None)  # fails even at the weak end


def test_frontier_intensities_from_measured_rates():
    assert frontier_intensities({1: 0.0, 2: 0.1, 3: 0.5, 4: 0.9, 5: 1.0}) == (4, 2)
    assert frontier_intensities({1: 0.0, 2: 0.3}) == (None, 1)
    assert frontier_intensities({1: 0.9, 2: 1.0}) == (1, None)


def test_integer_bisection_stops_at_neighbours():
    calls = []

    def killed_at(epochs):
        calls.append(epochs)
        return epochs <= 3  # fewer epochs: more harm

    assert Bisection(killed_at, weak=11, strong=1, steps=10, integer=True).run() == (3, 4)
    assert all(float(c).is_integer() for c in calls) and len(calls) == len(set(calls))


def test_probe_laps_stop_once_the_verdict_cannot_change():
    from marmot_hub.frontier.probes import kill_decided, sample_laps

    driven = []

    def lap(i, outcome):
        driven.append(i)
        return outcome

    assert sample_laps((lap(i, 40) for i in range(5)), 5) == [40] * 4  # 4 of 5 OOB is >= 0.8 whatever the fifth gives
    assert driven == [0, 1, 2, 3]  # the fifth lap is not driven
    driven.clear()
    assert sample_laps((lap(i, None if i % 2 else 40) for i in range(5)), 5) == [40, None, 40, None]  # between the levels
    # a mutant with 0 of 8 OOB laps so far cannot be killed by the rest against an original with 0 of 8
    assert sample_laps((None for _ in range(8)), 8, kill_decided(8, 0, 8, 0.05)) == [None] * 5
    assert sample_laps((50 for _ in range(8)), 8, kill_decided(8, 0, 8, 0.05)) == [50] * 4  # 4 of 8 is already significant


def test_a_killed_configuration_that_has_collapsed_joins_no_set(capsys):
    """Dave-2's TRD 0.95 (5 % of the data) was killed with a steering correlation of -0.34."""
    from marmot_hub.frontier.mutants import RESPONSIVE, responsive

    probes = {0.95: {"steering_correlation": -0.34}, 0.5: {"steering_correlation": RESPONSIVE}}
    assert responsive("TRD", 0.95, probes) is None and "TRD: 0.95 is killed but has collapsed" in capsys.readouterr().out
    assert responsive("TRD", 0.5, probes) == 0.5 and responsive("TRD", None, probes) is None


def test_placements_find_the_sharpest_curve_and_the_straightest_stretch():
    from marmot_hub.case_studies import get_case_study
    from marmot_hub.sim.environment import placement_position
    from marmot_hub.sim.circuits import SPACING
    from marmot_hub.sim.environment import VIEW_AHEAD

    world = get_case_study("leorover").world
    for name in ("circuit-1", "circuit-2"):
        circuit = world.circuit(name)
        bend = {}
        for placement in ("curve", "straight"):
            seen = round((placement_position(circuit, 0.8, placement) * circuit.length - VIEW_AHEAD) / SPACING)
            bend[placement] = np.abs(circuit.curvature[np.arange(seen, seen + 200) % len(circuit.curvature)]).mean()
        assert bend["curve"] > 1.5 * bend["straight"], bend  # circuit-1 bends everywhere: no true straight


def test_each_world_says_what_calibration_searches():
    """The lab searches its 13 corruptions and 7 environmental kinds at placements; the road world
    has no image filters and calibrates rain, fog and snow over ThirdEye's 10..100 %, for the whole
    run (the day/night cycle has no intensity)."""
    from marmot_hub.case_studies import get_case_study
    from marmot_hub.frontier.calibration import CalibrationConfig, anomaly_searches

    lab = get_case_study("leorover").world
    searches = anomaly_searches(CalibrationConfig(), ["circuit-1"], lab)
    assert sum(s.group == "external_filter" for s in searches) == 13
    assert {s.placement for s in searches if s.group == "external_environmental"} == {"curve", "straight"}
    fog = next(s for s in searches if s.kind == "fog")
    assert (fog.weak, fog.strong, fog.setting(6.5)) == (0.0, 10.0, "6.5")
    fork = next(s for s in searches if s.kind == "fork")
    assert (fork.strong, fork.setting(0.5)) == (1.0, f"0.5:{fork.position:g}:{fork.side}")

    road = get_case_study("dave2").world
    searches = anomaly_searches(CalibrationConfig(), ["lake"], road)
    assert [(s.key, s.weak, s.strong, s.setting(55.0)) for s in searches] == [
        (f"anomaly:{kind}:lake", 10.0, 100.0, "55") for kind in ("rain", "fog", "snow")]
    drive = road.probe_scenario(EvaluationRecording(circuits=["lake"]), Drive("external_environmental", "lake", "dave2",
                                "misbehaving", "fog", "55"), np.random.default_rng(0), 0.25)
    assert (drive.laps, drive.weather.kind, drive.weather.intensity) == (0.25, "fog", 55.0)
    for bad in (CalibrationConfig(environmental=["daynight"]), CalibrationConfig(corruptions=["fog"])):
        with pytest.raises(MarmotError, match="calibration.(environmental|corruptions): unknown"):
            bad.check("dave2 preset", road)


def test_auto_on_a_kind_without_intensity_is_refused(tmp_path):
    from marmot_hub.case_studies import get_case_study
    from marmot_hub.record import load_preset

    case = get_case_study("dave2")
    text = case.preset_file("smoke").read_text().replace("misbehaving: [fog:100,", "misbehaving: [daynight:auto, fog:100,")
    (tmp_path / "p.yaml").write_text(text)
    with pytest.raises(MarmotError, match="daynight has no intensity to calibrate"):
        load_preset(str(tmp_path / "p.yaml"), case)


def test_auto_settings_come_from_calibration_or_are_not_driven():
    from marmot_hub.errors import MarmotError
    from marmot_hub.record import CorruptionDrives, EnvironmentalDrives, EvaluationRecording, plan_evaluation

    class Index:
        driving_model, entries = "leorover-dnn", []

    cfg = EvaluationRecording(circuits=["circuit-1", "circuit-2"], threshold=0,
                              external_filter=CorruptionDrives(1, {"fog": ["auto", 2.0]}, {}),
                              external_environmental=EnvironmentalDrives(1, 0.3, ["fork:auto:straight"], []))
    calibrated = [{"kind": "fog", "circuit": "circuit-1", "role": "misbehaving", "setting": "6.5"},
                  {"kind": "fork", "circuit": "circuit-2", "role": "misbehaving", "placement": "curve", "setting": "0:0.2:right"},
                  {"kind": "fork", "circuit": "circuit-2", "role": "misbehaving", "placement": "straight", "setting": "0.5:0.6:right"}]
    plan = plan_evaluation(cfg, Index(), calibrated)
    assert [d.severity for d in plan["external_filter-circuit-1"]] == ["6.5", "2"]
    assert [d.severity for d in plan["external_filter-circuit-2"]] == ["2"]  # no fog frontier there: not driven
    assert [d.severity for d in plan["external_environmental-circuit-2"]] == ["0.5:0.6:right"]
    assert "external_environmental-circuit-1" not in plan
    with pytest.raises(MarmotError, match="marmot calibrate"):
        plan_evaluation(cfg, Index(), None)


def test_mutation_parameters_may_be_auto_but_nothing_else_textual():
    from marmot_hub.errors import MarmotError
    from marmot_hub.training.mutations import OPERATORS, Mutation

    assert Mutation("TUD", "auto").parameter == "auto"
    with pytest.raises(MarmotError, match="number or 'auto'"):
        Mutation("TUD", "most")
    for op in OPERATORS.values():  # every searchable operator's range is valid for it, from harmless to strong
        assert op.strong is None or (op.check(op.strong) is None and (op.weak is None or op.check(op.weak) is None))
    with pytest.raises(MarmotError, match="no search range"):
        Mutation("ACH", "auto")  # a choice of activations: nothing to bisect


def test_searched_mutants_are_left_to_the_search_and_every_preset_loads():
    from marmot_hub.case_studies import get_case_study
    from marmot_hub.record import load_preset
    from marmot_hub.training.recipes import load_recipe
    from marmot_hub.training.zoo import plan_zoo

    case = get_case_study("leorover")
    for preset in case.presets:
        load_preset(preset, case).calibration.check(preset, case.world)
        recipe = load_recipe("mutants", preset, case)
        planned = {(s.mutation.operator, s.mutation.parameter) for s in plan_zoo(preset, case) if s.mutation}
        explicit = {(m.operator, m.parameter) for m in recipe.misbehaving + recipe.non_misbehaving if m.parameter != "auto"}
        assert planned == explicit and recipe.search.laps >= 1
    assert {m.operator for m in load_recipe("mutants", "paper", case).misbehaving} == {"HLR", "TAN", "TCL", "TUD", "TRD", "HNE"}


def test_drives_aimed_at_misbehaving_may_go_on_until_their_oob():
    """The paper drove its anomaly recordings until the out-of-bounds: `misbehaving_laps` is how far
    a drive aimed at the misbehaving set may go; the same drive cut at one lap is its beginning.
    `internal_laps` holds the mutants' drives to one length whatever their aim."""
    from marmot_hub.case_studies import get_case_study
    from marmot_hub.record import TARGETS

    lab = get_case_study("leorover").world
    cfg = EvaluationRecording(circuits=["circuit-1"], laps=1.0, nominal_laps=0.5, misbehaving_laps=2.0)
    aimed = {target: Drive("external_filter", "circuit-1", "leorover-dnn", target, "fog", "2") for target in TARGETS}
    assert [cfg.drive_laps(d) for d in (*aimed.values(), Drive("nominal", "circuit-1", "leorover-dnn"))] == [2.0, 1.0, 0.5]
    long, short = (lab.run_episode(lab.evaluation_scenario(cfg, d, np.random.default_rng(3)), lab.expert(), 3)
                   for d in aimed.values())
    assert (long.laps_completed, short.laps_completed, long.oob_frame) == (2, 1, None)
    np.testing.assert_array_equal(long.frames["image"][:short.num_frames], short.frames["image"])
    np.testing.assert_array_equal(long.frames["action"][:short.num_frames], short.frames["action"])
    mutant = Drive("internal", "circuit-1", "mutant-tcl-0.5-1", "misbehaving", "TCL", "0.5")
    assert cfg.drive_laps(mutant) == 2.0 and replace(cfg, internal_laps=0.5).drive_laps(mutant) == 0.5
