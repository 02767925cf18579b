"""`marmot serve`: the Udacity simulator's protocol, online monitors and lap recording, driven over
a real socket by the simulator stand-in (marmot_hub.udacity.client)."""

import base64
import json
import socket

import numpy as np
import pandas as pd
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from marmot_hub.case_studies import get_case_study
from marmot_hub.datasets import load_dataset, read_episodes
from marmot_hub.errors import MarmotError
from marmot_hub.evaluation.scoring import score_run
from marmot_hub.models import build_model
from marmot_hub.udacity.client import SimulatorConnection, drive_through_server, simulator_url
from marmot_hub.udacity.server import start_server
from marmot_hub.udacity.session import ONLINE_SCORES
from marmot_hub.udacity.telemetry import TelemetryError, parse_telemetry, telemetry_message
from test_cli import error_line, marmot

CASE = get_case_study("dave2")
WORLD = CASE.world
VALUES = {"speed": 28.5, "cte": -0.75, "lap": 2, "waypoint": 14, "crash": 1, "tot_obes": 3, "tot_crashes": 0,
          "distance": 812.25, "sim_time": 61000, "ang_diff": 4.5, "brake": 0}


def frame():
    track, renderer = WORLD.build_world(WORLD.scenario("lake"))
    return renderer.render(track.pose_at(120.0), np.random.default_rng(0))


@pytest.fixture(scope="module")
def untrained(tmp_path_factory):
    """An untrained Dave-2 in a model folder with its index: enough for the server to drive."""
    models = tmp_path_factory.mktemp("models")
    torch.manual_seed(0)
    build_model(CASE.driving_config()).save_pretrained(models / "dave2")
    (models / "index.json").write_text(json.dumps([{"name": "dave2", "role": "driving", "belongs_to": None}]))
    return models / "dave2"


def test_telemetry_as_the_simulator_sends_it():
    image = frame()
    message = telemetry_message(image, VALUES, 0.1, 0.5)
    assert all(isinstance(v, str) for v in message.values())  # Unity sends every value as text
    telemetry = parse_telemetry(message, CASE.image_shape)
    assert telemetry.values == pytest.approx(VALUES) and (telemetry.lap, telemetry.crash) == (2, True)
    assert telemetry.image.shape == CASE.image_shape and np.abs(telemetry.image.astype(int) - image).mean() < 4  # JPEG
    garbage = base64.b64encode(b"not an image").decode()
    for broken, expected in [({k: v for k, v in message.items() if k != "speed"}, "missing field.*'speed'"),
                             ({**message, "image": "%%%"}, "field 'image'"), ({**message, "image": garbage}, "field 'image'"),
                             ({**message, "cte": "left"}, "field 'cte': expected a number"), ([1, 2], "object")]:
        with pytest.raises(TelemetryError, match=expected):
            parse_telemetry(broken, CASE.image_shape)
    original_build = {k: message[k] for k in ("image", "speed", "steering_angle", "throttle")}  # Udacity's own simulator
    assert np.isnan(parse_telemetry(original_build, CASE.image_shape).values["cte"])


def test_bad_frames_a_second_simulator_and_a_disconnect_mid_lap(untrained, tmp_path):
    """Bad input gets a log line and a 'manual' reply (the simulator goes on); a second simulator is
    refused; the lap driven when the simulator goes away is recorded."""
    record = tmp_path / "served"
    process, port = start_server(["--model", str(untrained), "--record", str(record), "--max-laps", "3"], tmp_path / "serve.log")
    try:
        simulator = SimulatorConnection(simulator_url(port))
        assert simulator.receive() == ("steer", pytest.approx({"steering_angle": "0.0", "throttle": "0.0", "confidence": "1",
                                                               "loss": "0.0", "max_laps": "3", "uncertainty": "-1.0"}))
        with pytest.raises(MarmotError, match="refused"):
            SimulatorConnection(simulator_url(port))
        good = telemetry_message(frame(), {**VALUES, "lap": 1, "crash": 0}, 0.0, 0.0)
        replies = []
        for data in [good, {k: v for k, v in good.items() if k != "speed"}, {**good, "image": "AAAA"}, {}, good, good]:
            simulator.emit("telemetry", data)
            replies.append(simulator.receive())
        simulator.close()
        assert [event for event, _ in replies] == ["steer", "manual", "manual", "manual", "steer", "steer"]
        steering, throttle = (float(replies[0][1][k]) for k in ("steering_angle", "throttle"))
        assert throttle == pytest.approx(WORLD.car.throttle(steering, VALUES["speed"]))  # ThirdEye's formula
        assert replies[0][1]["max_laps"] == "3"
        process.terminate()
        assert process.wait(60) == 0
    finally:
        process.kill()
    log = (tmp_path / "serve.log").read_text()
    assert "missing field(s) 'speed'" in log and "field 'image'" in log and "refused a second simulator" in log
    load_dataset(record)
    [episode] = read_episodes(record)
    assert (episode["num_frames"], episode["lap"], episode["group"], episode["driver"]) == (3, 1, "nominal", "dave2")


@pytest.mark.slow
def test_two_laps_through_marmot_serve(dave2_smoke, tmp_path):
    """The Done-when of the Udacity bridge: every frame answered, a dataset LeRobotDataset loads, its
    OOB episodes the client's own, online monitor scores equal to `marmot score`'s offline ones."""
    run, _ = dave2_smoke
    scored = tmp_path / "run"  # a run folder holding the recording and the smoke run's models
    (scored / "datasets").mkdir(parents=True)
    (scored / "models").symlink_to(run / "models")
    record, monitors = scored / "datasets" / "udacity-served", ["MR5", "SelfOracle-VAE"]
    process, port = start_server(["--model", str(run / "models" / CASE.driving_model), *sum((["--monitor", m] for m in monitors), []),
                                  "--threshold-from", str(run), "--record", str(record), "--max-laps", "2", "--track", "lake"],
                                 tmp_path / "serve.log")
    try:
        drive = drive_through_server(simulator_url(port), WORLD, WORLD.scenario("lake", laps=2.0), seed=0)
        assert process.wait(300) == 0  # the simulator drove its max laps: the server stops
    finally:
        process.kill()
    episode = drive.episode
    assert len(drive.replies) == episode.num_frames and {r["event"] for r in drive.replies} == {"steer"}
    assert set(drive.laps) == {1, 2}

    dataset = load_dataset(record)
    assert isinstance(dataset, LeRobotDataset) and (dataset.num_episodes, dataset.num_frames) == (2, episode.num_frames)
    for lap, annotation in zip((1, 2), read_episodes(record)):
        frames = np.flatnonzero(drive.laps == lap)
        own = [int(f - frames[0]) for f in episode.oob_frames if drive.laps[f] == lap]
        assert (annotation["lap"], annotation["num_frames"], annotation["oob_frames"]) == (lap, len(frames), own)
    assert len(episode.oob_frames) > 0  # the smoke run's one-epoch Dave-2 leaves the road: the check above is not vacuous

    online = pd.read_parquet(record / ONLINE_SCORES)
    offline = score_run(scored, monitors)
    both = offline.merge(online, on=["monitor", "dataset", "episode_index", "frame_index"], suffixes=("", "_online"))
    assert len(both) == len(offline) == len(monitors) * episode.num_frames
    # a frame alone and a batch take different oneDNN kernels, whose fp32 sums round differently
    # (up to 3.6e-7 apart seen); an MR score, a difference of two outputs, keeps that whole
    np.testing.assert_allclose(both["score_online"], both["score"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(both["score_filtered_online"], both["score_filtered"], rtol=1e-5, atol=1e-6)
    thresholds = json.loads((run / "metrics.json").read_text())["thresholds"]
    assert (both["alarm"] == (both["score_filtered_online"] > both["monitor"].map(thresholds))).all()
    first = online[online["monitor"] == monitors[0]].sort_values(["episode_index", "frame_index"])
    np.testing.assert_allclose([float(r["uncertainty"]) for r in drive.replies], first["score_filtered"], rtol=1e-12)


def test_serve_refuses_what_it_cannot_serve(untrained, tmp_path):
    """Exit 2 and one line naming the problem, before anything listens or is written."""
    (tmp_path / "run").mkdir()
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    for args, expected in [(["--host", "127.0.0.1", "--port", str(busy.getsockname()[1])], "cannot listen"),
                           (["--case-study", "leorover"], "does not drive the Udacity simulator"),
                           (["--threshold-from", str(tmp_path / "run"), "--monitor", "MR5"], "metrics.json: missing"),
                           (["--monitor", "MR9"], "unknown monitor 'MR9'"),
                           (["--max-laps", "0"], "--max-laps")]:
        code, _, err = marmot("serve", "--model", str(untrained), "--record", str(tmp_path / "rec"), *args)
        assert code == 2 and expected in error_line(err)
        assert not (tmp_path / "rec").exists()
