"""Closed-loop supervision: safety actions frame by frame, and re-drives that reproduce the recordings
(`marmot supervise` on the smoke run: test_benchmark, beside the user monitor)."""

import json

import numpy as np
import pytest

from alarm_monitor import AlarmAt
from marmot_hub.case_studies import get_case_study
from marmot_hub.datasets import iter_episodes
from marmot_hub.executor import torch_threads
from marmot_hub.monitors import LiveMonitor, ar_filter
from marmot_hub.supervision import ACTIONS, SupervisedDriver, build_action
from marmot_hub.supervision.supervise import FILTER_K, recorded_drives, supervise_scenario, supervised_drive

LAB, ROAD = get_case_study("leorover"), get_case_study("dave2")
THRESHOLD = 0.3  # below 1/H_10: one frame scored 1 alarms at once
LATENCY = 2


def _drive(case, action: str, start: int, stop: int, command, laps=0.3):
    """A constant-command model supervised by a monitor that scores 1 on frames [start, stop)."""
    world = case.world
    monitor = LiveMonitor(AlarmAt(start, stop), THRESHOLD, FILTER_K)
    driver = SupervisedDriver(world.model_driver(lambda frame: np.asarray(command, np.float32)), world.expert(), monitor,
                              build_action(action, LATENCY, case.fps), seed=0)
    episode = world.run_episode(world.scenario(case.evaluation_tracks[0], laps=laps), driver, 3)
    scores = ((np.arange(episode.num_frames) >= start) & (np.arange(episode.num_frames) < stop)).astype(float)
    alarms = ar_filter(scores, FILTER_K) > THRESHOLD
    delayed = np.concatenate([np.zeros(LATENCY, bool), alarms[:-LATENCY]])
    assert driver.alarms == alarms.tolist()
    return episode, driver, delayed


def test_actions_are_registered_and_bad_ones_named():
    assert set(ACTIONS) == {"slow", "stop", "handover"}
    with pytest.raises(Exception, match="unknown safety action 'brake'; valid: slow, stop, handover"):
        build_action("brake", 0, 10)


def test_a_benchmark_and_supervisors_of_one_run_exclude_each_other(tmp_path):
    """Supervisors share the run's lock (several may merge into supervision.json side by side);
    `marmot benchmark` holds it alone, so neither starts while the other rewrites the run."""
    from marmot_hub.case_studies import remember_case_study
    from marmot_hub.errors import MarmotError
    from marmot_hub.files import RUN_LOCK, locked
    from marmot_hub.pipeline import run_benchmark
    from marmot_hub.supervision.supervise import SupervisionConfig, supervise_run

    case = get_case_study("leorover")
    remember_case_study(tmp_path, case)
    with locked(tmp_path / RUN_LOCK):
        with pytest.raises(MarmotError, match="a marmot benchmark is running on this run"):
            supervise_run(tmp_path, SupervisionConfig(monitors=["MR1"]))
    with locked(tmp_path / RUN_LOCK, shared=True), locked(tmp_path / RUN_LOCK, busy="busy", shared=True):
        with pytest.raises(MarmotError, match="another marmot benchmark or supervise is running"):
            run_benchmark("smoke", tmp_path, case)


def test_slow_caps_the_speed_from_latency_frames_after_the_alarm_until_the_hold_time_passes():
    command = (0.3, 0.2)
    episode, driver, delayed = _drive(LAB, "slow", 5, 9, command)
    hold = driver.action.hold_frames
    capped = np.array([delayed[max(0, t - hold + 1):t + 1].any() for t in range(episode.num_frames)])
    linear = episode.frames["state"][:, LAB.world.state_names.index("linear_executed")]
    limit = np.float32(driver.action.fraction * LAB.world.rover.max_linear)
    assert capped.sum() > hold and not capped[:5 + LATENCY].any()
    np.testing.assert_array_equal(linear[capped], limit)
    np.testing.assert_array_equal(linear[~capped], np.float32(command[0]))
    assert driver.action.interventions == 1 and [c.speed_cap < 1 for c in driver.controls] == capped.tolist()


def test_stop_ends_the_drive_at_a_standstill():
    episode, driver, _ = _drive(LAB, "stop", 5, 6, (0.3, 0.2))
    assert episode.stopped and episode.num_frames == 5 + LATENCY + 1 and episode.oob_frame is None
    np.testing.assert_array_equal(episode.frames["state"][-1, -2:], [0.0, 0.0])


def test_handover_gives_the_expert_the_wheel_for_the_hold_time_then_the_model_again():
    command = np.array([0.3, 0.2], np.float32)
    episode, driver, delayed = _drive(LAB, "handover", 5, 8, command, laps=0.5)
    start, hold = 5 + LATENCY, driver.action.hold_frames
    expert = np.array([c.expert for c in driver.controls])
    assert expert[start:start + hold].all() and not expert[:start].any() and not expert[start + hold:].any()
    actions = episode.frames["action"]
    assert (actions[~expert] == command).all()
    assert not (actions[expert] == command).all(axis=1).any()  # the expert's own commands
    assert episode.num_frames > start + hold and driver.action.interventions == 1


def test_road_slow_brakes_to_the_capped_speed_and_stop_to_zero():
    speed = ROAD.world.state_names.index("speed")
    slow, driver, _ = _drive(ROAD, "slow", 150, 600, (0.0,), laps=0.2)
    cap = driver.action.fraction * ROAD.world.car.max_speed_mph
    mph = slow.frames["state"][:, speed]
    assert mph[150] > cap and mph[150 + LATENCY + 60:600].max() <= cap + 0.1
    stop, _, _ = _drive(ROAD, "stop", 150, 151, (0.0,), laps=0.2)
    assert stop.stopped and stop.frames["state"][-1, speed] < 1.0 and stop.num_frames < 150 + LATENCY + 3 * ROAD.fps


@pytest.mark.slow
def test_a_monitor_that_never_alarms_reproduces_the_recording(smoke):
    run, _ = smoke
    scenarios, _ = recorded_drives(run)
    failing = [s for s in scenarios if s.misbehaved]
    chosen = [next(s for s in failing if s.group == "internal"), next(s for s in failing if s.group != "internal")]
    for drive in chosen:
        with torch_threads(1):  # as the smoke run was recorded
            episode, driver = supervised_drive(LAB.name, str(run / "models"), "alarm_monitor:never", drive, 0.5, "stop", 0)
        recorded = next(f for a, f in iter_episodes(run / "datasets" / drive.dataset) if a["episode_index"] == drive.episode_index)
        assert episode.oob_frame == drive.oob_frame is not None and not episode.stopped
        for key in ("image", "state", "action", "oob"):
            np.testing.assert_array_equal(episode.frames[key], recorded[key], err_msg=f"{drive.dataset}: {key}")
        assert not any(driver.alarms) and driver.action.interventions == 0


@pytest.mark.slow
def test_a_re_drive_from_the_recorded_prefix_is_the_whole_re_drive(smoke):
    """The supervisor's shortcut (recorded commands and scores up to the first effect) gives the
    outcome of driving the whole scenario with the monitor online."""
    run, _ = smoke
    import pandas as pd

    scores = pd.read_parquet(run / "scores.parquet")
    threshold = json.loads((run / "metrics.json").read_text())["thresholds"]["MR2"]
    scenarios, commands = recorded_drives(run)
    for drive in (s for s in scenarios if s.group == "external_filter"):
        rows = scores[(scores["monitor"] == "MR2") & (scores["dataset"] == drive.dataset) & (scores["episode_index"] == drive.episode_index)]
        raw = rows.sort_values("frame_index")["score"].to_numpy()
        above = np.flatnonzero(ar_filter(raw, FILTER_K) > threshold / 2)
        if not len(above):
            continue
        for action in ("slow", "handover"):
            with torch_threads(1):
                shortcut = supervise_scenario(LAB.name, str(run / "models"), "MR2", drive, threshold, LATENCY,
                                              [(action, 0.5, int(above[0]))], commands[drive.dataset][drive.episode_index]["action"],
                                              raw)[0]
                whole, driver = supervised_drive(LAB.name, str(run / "models"), "MR2", drive, threshold / 2, action, LATENCY)
            assert driver.action.effect_frames[0] == above[0] + LATENCY
            assert shortcut["frames"] == whole.num_frames and shortcut["oob_frame"] == whole.oob_frame
            assert shortcut["interventions"] == driver.action.interventions
        return
    pytest.fail("MR2 alarms at half its threshold on no external-filter drive of the smoke run")
