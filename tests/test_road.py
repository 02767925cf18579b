"""The Dave-2 case study's road world: track, car, the Udacity out-of-bounds rule, weather, and
ThirdEye's Dave-2 network."""

import json

import cv2
import numpy as np
import pytest
import torch

from marmot_hub.case_studies import get_case_study
from marmot_hub.errors import MarmotError
from marmot_hub.models import Dave2Config, Dave2Net, build_model, load_model
from marmot_hub.sim.road.car import MPH, CarConfig
from marmot_hub.sim.road.track import SPACING
from marmot_hub.sim.road.weather import Weather
from marmot_hub.sim.road.world import RoadScenario
from test_cli import marmot

CASE = get_case_study("dave2")
WORLD = CASE.world


def test_case_study_facts():
    """SPEC §11b: 160x320 RGB at ~30 FPS, one steering output, reaction 0..300 frames in steps of 30."""
    assert (CASE.fps, CASE.image_shape, CASE.action_names) == (30, (160, 320, 3), ("steering",))
    assert CASE.reaction_frames == tuple(range(0, 301, 30))
    assert CASE.protocol == "per_oob_episode"
    assert set(CASE.anomaly_kinds["external_environmental"]) == {"rain", "fog", "snow", "daynight"}


def test_track_is_drivable_and_seeded():
    track = WORLD.circuit("lake")
    assert np.abs(track.curvature).max() <= 1 / track.spec.min_radius
    assert np.abs(track.curvature).max() > 1 / 40  # curves of varied radius, some sharp
    np.testing.assert_array_equal(track.centre, WORLD.circuit("lake").centre)
    s, cte = track.locate(track.pose_at(100.0, 1.5)[:2])
    assert abs(s - 100.0) < SPACING and abs(cte - 1.5) < 1e-6
    with pytest.raises(MarmotError, match="lake"):
        WORLD.circuit("jungle")


@pytest.mark.parametrize("reverse", [False, True])
def test_expert_laps_both_ways_without_an_obe(reverse):
    episode = WORLD.run_episode(RoadScenario("lake", reverse=reverse, laps=1.0), WORLD.expert(), 0)
    state = episode.frames["state"]
    assert episode.oob_frames == () and episode.laps_completed == 1
    assert np.abs(state[:, WORLD.state_names.index("cte")]).max() < 1.0
    speed = state[:, WORLD.state_names.index("speed")]
    assert 25 < np.median(speed) <= 31  # ThirdEye's drive loop settles near the Udacity car's top speed, 30 mph
    moved = np.linalg.norm(np.diff(state[:, :2], axis=0), axis=1) * WORLD.fps * MPH  # the car's own motion
    assert abs(np.median(moved) - np.median(speed)) < 0.5  # the state's speed is in mph, as the simulator's
    assert episode.frames["image"].shape[1:] == CASE.image_shape


class Straight:
    """A driver that never steers: it leaves the road at every curve."""

    def reset(self, track, rng, world):
        pass

    def act(self, frame, pose):
        return np.zeros(1, np.float32), np.zeros(1, np.float32)


def test_obe_puts_the_car_back_and_driving_goes_on():
    """The Udacity rule: each OBE is one flagged frame, the car restarts at the next waypoint, so
    one recording holds several OOB episodes."""
    episode = WORLD.run_episode(RoadScenario("lake", laps=1.0), Straight(), 0)
    oob, cte = episode.frames["oob"], episode.frames["state"][:, WORLD.state_names.index("cte")]
    assert len(episode.oob_frames) >= 3 and episode.oob_frame == episode.oob_frames[0]
    assert list(np.flatnonzero(oob)) == list(episode.oob_frames)
    limit = WORLD.circuit("lake").boundary
    for t in episode.oob_frames:
        assert abs(cte[t]) > limit and abs(cte[t + 1]) < 0.3  # back on the centre line
    assert episode.laps_completed == 1


def test_same_seed_same_frames():
    scenario = RoadScenario("lake", laps=0.05, weather=Weather("rain", 60))
    a, b = (WORLD.run_episode(scenario, WORLD.expert(0.5), 3) for _ in range(2))
    c = WORLD.run_episode(scenario, WORLD.expert(0.5), 4)
    np.testing.assert_array_equal(a.frames["image"], b.frames["image"])
    np.testing.assert_array_equal(a.frames["state"], b.frames["state"])
    assert not np.array_equal(a.frames["image"], c.frames["image"])


def _view(weather=None, time_s=0.0):
    track, renderer = WORLD.build_world(RoadScenario("lake", weather=weather))
    return renderer.clean(track.pose_at(50.0), time_s)


def _far_contrast(frame):
    """Grey-level spread of the rows just below the horizon (the distant road and grass)."""
    return float(cv2.cvtColor(frame[56:80], cv2.COLOR_RGB2GRAY).std())


def test_fog_hides_the_distance_more_as_it_thickens():
    clear, light, thick = _view(), _view(Weather("fog", 20)), _view(Weather("fog", 100))
    assert _far_contrast(clear) > _far_contrast(light) > _far_contrast(thick)
    near = slice(110, 130)  # the road just ahead stays visible under all but the thickest fog
    assert np.abs(light[near].astype(int) - clear[near]).mean() < np.abs(thick[near].astype(int) - clear[near]).mean()


def test_rain_and_snow_fall_and_change_the_ground():
    clear = _view()
    for kind in ("rain", "snow"):
        weak, strong = _view(Weather(kind, 10)), _view(Weather(kind, 100))
        assert np.abs(strong.astype(int) - clear).mean() > np.abs(weak.astype(int) - clear).mean() > 1
    assert _view(Weather("snow", 100))[100:130].mean() > clear[100:130].mean() + 30  # covered in white


def test_night_falls_and_headlights_light_the_road():
    noon, night = _view(Weather("daynight"), 0.0), _view(Weather("daynight"), 30.0)
    np.testing.assert_array_equal(noon, _view())
    assert night.mean() < 0.25 * noon.mean()
    ahead, verge = night[100:125, 140:180].mean(), night[100:125, :30].mean()
    assert ahead > 3 * verge  # the headlights' cone


def test_weather_is_checked():
    with pytest.raises(MarmotError, match="fog"):
        Weather("fog", 150)
    with pytest.raises(MarmotError, match="valid: rain, fog, snow, daynight"):
        WORLD.parse_anomaly("hail:50")


def test_drive_loop_throttle_is_thirdeyes():
    car = CarConfig()
    assert car.throttle(0.1, 20.0) == pytest.approx(1 - 0.01 - (20 / 35) ** 2)
    assert car.throttle(0.0, 36.0) == pytest.approx(1 - (36 / 10) ** 2)  # over MAX_SPEED: limit MIN_SPEED
    assert car.throttle(0.0, 20.0, 0.5) == pytest.approx(1 - (20 / 5) ** 2)  # a supervisor's cap scales both limits
    assert car.throttle(0.3, 20.0, 0.0) == -1.0


# ThirdEye's Keras Dave-2 (tsigalko18/ase22 utils_models.py, create_dave2_model without dropout) on
# its 80x160x3 input: every layer with its weights' shape, as Keras' model.summary() lists them
KERAS_DAVE2 = [("Conv2D", 24, 5, 2), ("Conv2D", 36, 5, 2), ("Conv2D", 48, 5, 2), ("Conv2D", 64, 3, 1), ("Conv2D", 64, 3, 1),
               ("Dropout", 0.05), ("Flatten",), ("Dense", 100), ("Dense", 50), ("Dense", 10), ("Dense", 1)]


def _keras_parameters(layers, shape=(80, 160, 3)) -> int:
    h, w, c = shape
    total = 0
    for layer in layers:
        if layer[0] == "Conv2D":
            _, out, k, stride = layer
            total += k * k * c * out + out
            h, w, c = (h - k) // stride + 1, (w - k) // stride + 1, out
        elif layer[0] == "Flatten":
            c, h, w = h * w * c, 1, 1
        elif layer[0] == "Dense":
            total += c * layer[1] + layer[1]
            c = layer[1]
    return total


def test_dave2_layers_and_parameters_are_thirdeyes():
    model = Dave2Net(Dave2Config())
    ours = []
    for module in model.layers:
        if isinstance(module, torch.nn.Conv2d):
            ours.append(("Conv2D", module.out_channels, module.kernel_size[0], module.stride[0]))
        elif isinstance(module, torch.nn.Dropout):
            ours.append(("Dropout", module.p))
        elif isinstance(module, torch.nn.Flatten):
            ours.append(("Flatten",))
        elif isinstance(module, torch.nn.Linear):
            ours.append(("Dense", module.out_features))
        else:
            assert isinstance(module, torch.nn.ELU)  # every hidden layer's activation
    assert ours == KERAS_DAVE2
    assert sum(p.numel() for p in model.parameters()) == _keras_parameters(KERAS_DAVE2) == 386_619


def test_dave2_starts_as_keras_initialises_its_layers():
    """Keras' defaults, as ThirdEye built its models: Glorot-uniform kernels, zero biases (torch's
    own default starts the dense layers at less than half that spread, with random biases)."""
    torch.manual_seed(0)
    for config in (Dave2Config(), CASE.driving_config(mc_dropout=True)):
        for layer in (m for m in build_model(config).layers if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear))):
            w = layer.weight.detach()
            receptive = w[0, 0].numel()  # kernel height x width; 1 for a dense layer
            bound = np.sqrt(6 / ((w.shape[0] + w.shape[1]) * receptive))  # sqrt(6 / (fan_in + fan_out))
            assert float(w.abs().max()) <= bound and not layer.bias.any()
            if w.numel() >= 1000:
                assert abs(float(w.std()) / (bound / np.sqrt(3)) - 1) < 0.05


def test_dave2_preprocessing_crops_resizes_and_converts_to_yuv():
    frames = np.random.default_rng(0).integers(0, 256, (2, 160, 320, 3), dtype=np.uint8)
    x = Dave2Net(Dave2Config()).preprocess(frames)
    assert x.shape == (2, 3, 80, 160) and x.dtype == torch.uint8
    expected = cv2.cvtColor(cv2.resize(np.ascontiguousarray(frames[1, 60:135]), (160, 80), interpolation=cv2.INTER_AREA), cv2.COLOR_RGB2YUV)
    np.testing.assert_array_equal(x[1].permute(1, 2, 0).numpy(), expected)
    with pytest.raises(ValueError, match="160, 320, 3"):
        Dave2Net(Dave2Config()).predict(np.zeros((1, 120, 160, 3), np.uint8))


def test_dave2_mc_dropout_variant_and_round_trip(tmp_path):
    mc = build_model(CASE.driving_config(mc_dropout=True))
    assert mc.config.activation == "relu"
    assert sum(isinstance(m, torch.nn.Dropout) for m in mc.layers) == 8  # after every hidden layer
    model = build_model(CASE.driving_config())
    model.save_pretrained(tmp_path / "dave2")
    frames = _view()[None]
    np.testing.assert_array_equal(load_model(tmp_path / "dave2").predict(frames), model.predict(frames))
    assert model.predict(frames).shape == (1, 1)


def test_selforacle_sees_thirdeyes_rgb_input():
    autoencoder = build_model(CASE.autoencoder_config("SAE"))
    frame = _view()
    x = autoencoder.preprocess(frame[None])
    assert x.shape == (1, 3, 80, 160)
    np.testing.assert_array_equal(x[0].permute(1, 2, 0).numpy(), cv2.resize(frame, (160, 80), interpolation=cv2.INTER_AREA))


def test_cli_drive_and_view_on_the_road(tmp_path):
    code, out, err = marmot("drive", "--case-study", "dave2", "--model", "expert", "--circuit", "lake", "--laps", "0.1",
                            "--anomaly", "fog:80", "--json")
    assert code == 0, err
    result = json.loads(out)
    assert result["oob_frames"] == [] and result["onset_frame"] == 0 and result["frames"] > 100
    code, _, err = marmot("drive", "--case-study", "dave2", "--model", "expert", "--circuit", "lake", "--anomaly", "hail")
    assert code == 2 and "unknown weather 'hail'" in err and len(err.strip().splitlines()) == 1
    code, out, err = marmot("view", "--case-study", "dave2", "--circuit", "lake", "--anomaly", "snow:50",
                            "--seconds", "2", "--out", str(tmp_path / "views.png"))
    assert code == 0, err
    assert cv2.imread(str(tmp_path / "views.png")) is not None


def test_side_cameras_see_the_road_from_either_side():
    """The left camera's view at a pose is the centre camera's view 0.8 m further left."""
    track, (centre, left, right) = WORLD.renderers(RoadScenario("lake"), side_cameras=True)
    x, y, yaw = pose = track.pose_at(120.0)
    normal = np.array([-np.sin(yaw), np.cos(yaw)])
    for renderer, side in ((left, 1), (right, -1)):
        shifted = np.array([*(np.array([x, y]) + side * 0.8 * normal), yaw])
        assert np.abs(renderer.clean(pose).astype(int) - centre.clean(shifted)).mean() < 1.0
        assert np.abs(renderer.clean(pose).astype(int) - centre.clean(pose)).mean() > 5.0


def test_training_recordings_hold_the_side_cameras(tmp_path):
    from marmot_hub.datasets import EpisodeAnnotation, EpisodeWriter, read_frames

    episode = WORLD.run_episode(RoadScenario("lake", laps=0.02), WORLD.expert(), 0, side_cameras=True)
    annotation = EpisodeAnnotation("dave2", "training", "lake", episode.num_frames, "expert", 0)
    with EpisodeWriter(tmp_path / "d", "marmot/d", CASE, WORLD.state_names, side_cameras=True) as writer:
        writer.add_episode(episode.frames, annotation, CASE.task)
    frames = read_frames(tmp_path / "d")
    for camera in ("image", "image_left", "image_right"):
        np.testing.assert_array_equal(frames[camera], episode.frames[camera])
    assert frames["action"].shape == (episode.num_frames, 1)
    with EpisodeWriter(tmp_path / "e", "marmot/e", CASE, WORLD.state_names) as writer:
        with pytest.raises(ValueError, match="image_left"):  # a front-camera dataset refuses side cameras
            writer.add_episode(episode.frames, annotation, CASE.task)


def test_driving_augmentation_is_thirdeyes():
    """A random camera of three with steering +-0.2, a flip that negates, a translation adding
    0.002 per frame pixel (+-50 px): from a straight label |steering| <= 0.3, above 0.1 exactly for
    the two side cameras."""
    from marmot_hub.training.augment import driving_augment

    rng = np.random.default_rng(0)
    images = torch.from_numpy(rng.integers(0, 256, (400, 3, 3, 8, 16), dtype=np.uint8))
    labels = torch.zeros((400, 1))
    augment = driving_augment(1.0, 0, (160, 320), 75)
    out, steered = augment(images, labels, np.random.default_rng(1))
    again, _ = augment(images, labels, np.random.default_rng(1))
    assert out.shape == (400, 3, 8, 16) and torch.equal(out, again)
    magnitude = steered.abs().numpy()
    assert magnitude.max() <= 0.3 + 1e-6 and 0.58 < (magnitude > 0.1).mean() < 0.75
    assert 0.4 < (steered > 0).float().mean() < 0.6  # flipped half the time
    untouched, same = driving_augment(0.0, 0, (160, 320), 75)(images, labels, np.random.default_rng(1))
    assert torch.equal(untouched, images[:, 0]) and torch.equal(same, labels)


def test_a_protocol_not_built_is_refused_in_one_line():
    from dataclasses import replace

    from marmot_hub.errors import MarmotError
    from marmot_hub.evaluation.protocol import check_protocol

    check_protocol(CASE)  # per_oob_episode is built
    with pytest.raises(MarmotError, match="per_frame_whatever"):
        check_protocol(replace(CASE, protocol="per_frame_whatever"))


@pytest.mark.slow
def test_record_and_train_dave2(dave2_smoke):
    """The smoke preset's training laps (three cameras) and zoo: Dave-2, its ensemble and MC-dropout
    variant on the side-camera data, SelfOracle on the centre frames; cards and weights load."""
    from marmot_hub.training.zoo import TrainingSet

    run = dave2_smoke[0]  # its record and train stages
    names = {e["name"] for e in json.loads((run / "models" / "index.json").read_text())}
    mutants = {n for n in names if n.startswith("mutant-")}
    assert names - mutants == {"dave2", "dave2-ensemble-1", "dave2-ensemble-2", "dave2-mcdropout",
                               "selforacle-sae", "selforacle-dae", "selforacle-cae", "selforacle-vae"}
    assert len(mutants) == 18 + 1 and "mutant-ach-softmax-1" in mutants and "mutant-rcd-1-1" in mutants  # + the search's TRD
    assert load_model(run / "models" / "mutant-ach-softmax-1").config.layer_activation == {"4": "softmax"}
    model = load_model(run / "models" / "dave2")
    data = TrainingSet(run)
    assert data.inputs(model).shape[1:] == (3, 3, 80, 160)  # centre, left, right
    assert data.inputs(load_model(run / "models" / "selforacle-sae")).shape[1:] == (3, 80, 160)
    card = (run / "models" / "dave2" / "README.md").read_text()
    assert "ThirdEye" in card and "training-lake" in card
    assert "dropout 0.0 after the last convolution" in (run / "models" / "mutant-rcd-1-1" / "README.md").read_text()
    assert "dropout 0.05 after every hidden layer, sampled" in (run / "models" / "dave2-mcdropout" / "README.md").read_text()
    code, out, err = marmot("drive", "--case-study", "dave2", "--model", str(run / "models" / "dave2"), "--circuit", "lake",
                            "--laps", "0.05", "--json")
    assert code == 0, err
    assert json.loads(out)["frames"] > 0


def test_thirdeyes_deepcrime_mutants_of_dave2():
    """ACH changes Keras layer 4's activation, RAW regularises layer 3 (Keras' 0.01), RCD the rate of
    layer 6, the dropout after the convolutions (1.0: none, as in Keras 2.2), and only that one in the MC-dropout
    twin; LCH the loss; TCL on a one-output model is Gaussian label noise."""
    from marmot_hub.training.mutations import Mutation, apply_mutation
    from marmot_hub.training.recipes import load_recipe
    from marmot_hub.training.trainer import FitConfig

    base = CASE.driving_config()
    ach = build_model(Mutation("ACH", "softsign").configure(base))
    assert isinstance(ach.layers[7], torch.nn.Softsign) and isinstance(ach.layers[5], torch.nn.ELU)  # conv 4 only
    torch.manual_seed(0)
    plain, raw = build_model(base), build_model(Mutation("RAW", "l1").configure(base))
    raw.load_state_dict(plain.state_dict())
    plain.eval(), raw.eval()  # no dropout: the losses differ by the penalty alone
    x, y = torch.zeros((2, 3, 80, 160), dtype=torch.uint8), torch.zeros((2, 1))
    conv3 = raw.layers[4]
    assert conv3.out_channels == 48
    with torch.no_grad():
        penalty = float(raw.training_loss(x, y) - plain.training_loss(x, y))
    assert penalty == pytest.approx(0.01 * float(conv3.weight.detach().abs().sum()), rel=1e-4)
    assert build_model(Mutation("RCD", 1.0).configure(base)).layers[10].p == 0.0
    twin_config = CASE.driving_config(**load_recipe("mcdropout", "quick", CASE).config_changes())
    twin = build_model(Mutation("RCD", 0.75).configure(twin_config))
    rates = [(type(layer).__name__, layer.p) for layer in twin.layers if isinstance(layer, torch.nn.Dropout)]
    assert rates == [("IntegerMaskDropout", 0.05)] * 4 + [("IntegerMaskDropout", 0.75)] + [("IntegerMaskDropout", 0.05)] * 3
    assert twin.layers[12].out_channels == 64 and twin.layers[14].p == 0.75  # after the fifth convolution
    lch = build_model(Mutation("LCH", "mae").configure(base))
    lch.load_state_dict(plain.state_dict())
    lch.eval()
    target = torch.full((2, 1), 0.5)
    with torch.no_grad():
        assert float(lch.training_loss(x, target)) == pytest.approx(float((plain(x) - target).abs().mean()), rel=1e-5)
    labels = torch.from_numpy(np.random.default_rng(0).normal(0, 0.2, (20000, 1)).astype(np.float32))
    _, noisy, _ = apply_mutation(Mutation("TCL", 0.25), x, labels, FitConfig(), np.random.default_rng(1), 0)
    assert float((noisy - labels).std()) == pytest.approx(0.25 * float(labels.std()), rel=0.03)
    with pytest.raises(MarmotError, match="one of exponential, hard_sigmoid"):
        Mutation("ACH", "swish")
