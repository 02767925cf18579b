"""The simulator: circuits, camera, out-of-bounds rule, expert, anomalies, determinism."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from marmot_hub.case_studies import get_case_study
from marmot_hub.case_studies.leorover import CIRCUITS
from marmot_hub.errors import MarmotError
from marmot_hub.sim.drivers import Expert, ExpertConfig
from marmot_hub.sim.environment import ENVIRONMENTAL_KINDS, EnvironmentalAnomaly
from marmot_hub.sim.episode import Corruption, Scenario, build_world, run_episode
from marmot_hub.sim.vehicle import RoverConfig, front_wheels, is_out_of_bounds, step

HSV_LO, HSV_HI = (2, 0, 36), (35, 255, 255)  # the driving model's tape mask (SPEC §11)

WORLD = get_case_study("leorover").world


def tape_mask(rgb):
    return cv2.inRange(cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV), HSV_LO, HSV_HI) > 0


def straight_views(count=1, seed=0, world=WORLD):
    """Frames along circuit-2's first long straight, where both lines are solid."""
    circuit, renderer = build_world(Scenario("circuit-2"), WORLD)
    rng = np.random.default_rng(seed)
    frames = []
    for s in np.linspace(0.28, 0.31, count) * circuit.length:
        assert abs(circuit.curvature[int(s / 0.01)]) < 1e-3
        pose = circuit.pose_at(s)
        frames.append((renderer.render(pose, rng), renderer.clean(pose)))
    return frames


def longest_straight(circuit):
    """Arc position where circuit's longest straight begins, and its length."""
    flat = np.abs(circuit.curvature) < 1e-3
    best, run, start = (0, 0), 0, 0
    for i, f in enumerate(np.concatenate([flat, flat])):
        run, start = (run + 1, start) if f else (0, i + 1)
        best = max(best, (run, start))
    return (best[1] % len(flat)) * 0.01, best[0] * 0.01


@pytest.mark.parametrize("name", list(CIRCUITS))
@pytest.mark.parametrize("reverse", [False, True])
def test_expert_completes_three_laps(name, reverse):
    episode = run_episode(Scenario(name, reverse=reverse, laps=3), Expert(), seed=3, world=WORLD)
    assert episode.oob_frame is None and not episode.frames["oob"].any()
    assert episode.laps_completed == 3
    assert np.abs(episode.frames["state"][:, 4]).max() < 0.1


def test_perturbed_expert_leaves_centre_but_stays_in_bounds():
    episode = run_episode(Scenario("train-2", laps=1), Expert(ExpertConfig(perturb_rate=0.5)), seed=4, world=WORLD)
    lateral = np.abs(episode.frames["state"][:, 4])
    assert episode.oob_frame is None and lateral.max() > 0.08
    executed, label = episode.frames["state"][:, 7], episode.frames["action"][:, 1]
    assert np.abs(executed - label).max() > 0.3  # executed steering perturbed, label the correction


def test_out_of_bounds_needs_both_front_wheels_past_the_line():
    circuit = WORLD.circuit("circuit-2")
    s = 0.3 * circuit.length
    rover = RoverConfig()
    limit = circuit.boundary
    for lateral, expected in [(0.0, False), (limit, False), (limit + rover.half_track - 0.01, False),
                              (limit + rover.half_track + 0.01, True), (-(limit + rover.half_track + 0.01), True)]:
        assert is_out_of_bounds(circuit, circuit.pose_at(s, lateral), rover) == expected, lateral


class Straight:
    """Drives straight ahead at a fixed speed, whatever it sees."""

    def reset(self, circuit, rng, world):
        pass

    def act(self, frame, pose):
        command = np.array([0.2, 0.0], np.float32)
        return command, command


def test_drive_off_the_road_is_flagged_at_the_right_frame():
    circuit = WORLD.circuit("circuit-2")
    rover = RoverConfig(slip=0.0)
    s0, length = longest_straight(circuit)
    assert length > 1.8
    start, heading = (s0 + 0.1) / circuit.length, 0.5
    x0, y0, road = circuit.pose_at(start * circuit.length)
    normal = np.array([-np.sin(road), np.cos(road)])
    pose = np.array([x0, y0, road + heading])
    # independent expectation: on a straight, the right front wheel's offset grows linearly
    expected = None
    for t in range(200):
        yaw = pose[2]
        right_wheel = pose[:2] + rover.front_axle * np.array([np.cos(yaw), np.sin(yaw)]) + rover.half_track * np.array([np.sin(yaw), -np.cos(yaw)])
        if (right_wheel - [x0, y0]) @ normal > circuit.boundary:
            expected = t
            break
        pose = step(pose, 0.2, 0.0, WORLD.dt)
    assert expected is not None and 10 < expected < 100
    assert (expected + 6) * 0.02 * np.cos(heading) < length - 0.2  # still beside the straight
    episode = run_episode(Scenario("circuit-2", start=start, start_heading=heading), Straight(), 0, replace(WORLD, rover=rover))
    assert episode.oob_frame == expected
    assert episode.frames["oob"][expected] and not episode.frames["oob"][:expected].any()
    assert episode.num_frames == expected + 6  # stops a few frames after the first OOB frame
    assert front_wheels(circuit.pose_at(0.0), rover).shape == (2, 2)


def test_mask_covers_both_lines_when_centred():
    mask = tape_mask(straight_views()[0][0])
    h, w = mask.shape
    left, right = mask[:, : w // 2], mask[:, w // 2 :]
    assert left.sum() > 150 and right.sum() > 150
    assert mask[h // 2 :, w // 2 - 20 : w // 2 + 20].mean() < 0.05  # the road between them: floor, sensor speckle


def mr_ops():
    rng = np.random.default_rng(0)

    def increase_contrast(img):
        hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
        hsv[..., 1] = 50
        return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)

    def add_noise(img):
        rate = rng.uniform(0, 0.2, img.shape) * rng.choice([-1, 1], img.shape)
        return np.clip(img + rate * 255, 0, 255).astype(np.uint8)

    return {
        "reduce_brightness": lambda img: cv2.subtract(img, np.full_like(img, 77)),
        "increase_contrast": increase_contrast,
        "add_noise": add_noise,
        "blur": lambda img: cv2.blur(img, (1, 5)),
        "flip": lambda img: img[:, ::-1].copy(),
    }


@pytest.mark.parametrize("op", list(mr_ops()))
def test_mr_image_operations_change_the_mask_but_keep_the_lines(op):
    changed = 0
    for image, clean in straight_views(8):
        before = tape_mask(image)
        after = tape_mask(mr_ops()[op](image))
        changed += (before != after).sum()
        tape = cv2.erode(tape_mask(clean).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        reference = tape[:, ::-1] if op == "flip" else tape
        kept = (after & reference).sum() / reference.sum()
        assert kept > 0.8, f"{op} erased the lines: {kept:.2f} of the tape mask kept"
    assert changed > 0, f"{op} leaves the driving model's input unchanged"


def test_same_seed_same_frames_other_seed_other_frames():
    scenario = Scenario("circuit-1", laps=0.2, corruption=Corruption("gaussian_noise", 2, onset_frame=20))
    a = run_episode(scenario, Expert(ExpertConfig(perturb_rate=0.5)), seed=5, world=WORLD)
    b = run_episode(scenario, Expert(ExpertConfig(perturb_rate=0.5)), seed=5, world=WORLD)
    c = run_episode(scenario, Expert(ExpertConfig(perturb_rate=0.5)), seed=6, world=WORLD)
    assert all(np.array_equal(a.frames[k], b.frames[k]) for k in a.frames)
    assert not np.array_equal(a.frames["image"][:10], c.frames["image"][:10])


def test_corruption_starts_at_onset_and_flags_anomaly():
    episode = run_episode(Scenario("circuit-1", laps=0.5, corruption=WORLD.parse_anomaly("fog:3")), Expert(), seed=0, world=WORLD)
    assert episode.onset_frame == 200
    assert not episode.frames["anomaly"][:200].any() and episode.frames["anomaly"][200:].all()


@pytest.mark.parametrize("kind", list(ENVIRONMENTAL_KINDS))
def test_environmental_anomalies_are_in_the_world(kind):
    anomaly = EnvironmentalAnomaly(kind, position=0.3, intensity=1.0)
    circuit, nominal = build_world(Scenario("circuit-2"), WORLD)
    _, changed = build_world(Scenario("circuit-2", environment=(anomaly,)), WORLD)
    near, far = circuit.pose_at(0.3 * circuit.length - 0.3), circuit.pose_at(0.8 * circuit.length)
    assert np.abs(changed.clean(near).astype(int) - nominal.clean(near)).mean() > 1.0
    bottom = slice(60, None)  # the near floor; the far rows may see across the room
    assert np.array_equal(changed.clean(far)[bottom], nominal.clean(far)[bottom])  # only where it was placed
    episode = run_episode(Scenario("circuit-2", laps=1, environment=(anomaly,)), Expert(), seed=0, world=WORLD)
    s_onset = episode.frames["state"][episode.onset_frame, 3] * circuit.length
    assert abs(s_onset - (0.3 * circuit.length - 1.2)) < 0.1  # flagged from when it comes into view


def test_bad_anomaly_names_and_severities_are_refused():
    for text in ["smoke:1", "fog:10.5", "fog:-1", "fog:x", "fork:1.5", "fork:0.5:0.2:middle"]:
        with pytest.raises(MarmotError):
            WORLD.parse_anomaly(text)
    with pytest.raises(MarmotError, match="valid: train-1"):
        WORLD.circuit("circuit-9")
