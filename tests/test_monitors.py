"""Monitors: MR transforms against independent expectations, AR filter, thresholds, online = offline."""

import json

import cv2
import numpy as np
import pytest
import torch

from marmot_hub.case_studies import get_case_study
from marmot_hub.errors import MarmotError
from marmot_hub.models import LeoRoverConfig, LeoRoverNet, SelfOracleAutoencoder, build_model
from marmot_hub.monitors import (BUILT_IN, MONITOR_NAMES, LiveMonitor, MetamorphicSuite, MonitorContext, ar_filter, build_monitor,
                                 checked_scores, false_alarm_threshold, gamma_threshold, get_mr, mc_dropout, paper_threshold)
from marmot_hub.sim.episode import Scenario, build_world

RNG = np.random.default_rng(0)
LEOROVER = get_case_study("leorover")


def road_frames(n=24):
    circuit, renderer = build_world(Scenario("circuit-1"), LEOROVER.world)
    rng = np.random.default_rng(1)
    return np.stack([renderer.render(circuit.pose_at(s), rng) for s in np.linspace(0, 3, n)])


def test_reduce_brightness():
    out = get_mr("MR1").transform(np.array([[[50, 200, 77]]], np.uint8).repeat(120, 0).repeat(160, 1), None)
    assert out[0, 0].tolist() == [0, 123, 0]


def test_increase_contrast_sets_saturation_keeps_hue_and_value():
    rows, cols = np.mgrid[0:120, 0:160]
    hsv = np.dstack([cols * 180 // 160, np.full((120, 160), 200), 100 + rows]).astype(np.uint8)
    image = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    before, after = (cv2.cvtColor(x, cv2.COLOR_RGB2HSV).astype(int) for x in (image, get_mr("MR2").transform(image, None)))
    hue_diff = np.abs(before[..., 0] - after[..., 0])
    assert np.minimum(hue_diff, 180 - hue_diff).max() <= 2
    assert np.abs(before[..., 2] - after[..., 2]).max() <= 1
    assert np.abs(after[..., 1] - 50).max() <= 2


def test_add_noise_is_bounded_seeded_and_signed():
    image = np.full((120, 160, 3), 128, np.uint8)
    a = get_mr("MR3").transform(image, np.random.default_rng(4)).astype(int) - 128
    b = get_mr("MR3").transform(image, np.random.default_rng(4)).astype(int) - 128
    c = get_mr("MR3").transform(image, np.random.default_rng(5)).astype(int) - 128
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.min() >= -51 and a.max() <= 51 and a.min() < -45 and a.max() > 45 and abs(a.mean()) < 0.5


def test_add_noise_changes_every_channel_independently():
    """Uniform on [-51, 51] has standard deviation 102 / sqrt(12) = 29.4 in each channel, not only in
    the first (OpenCV's `randu` with scalar bounds fills only channel 0 of a 3-channel array)."""
    frames = np.full((4, 120, 160, 3), 128, np.uint8)
    change = get_mr("MR3").transform_batch(frames, np.random.default_rng(0)).astype(float) - 128
    per_channel = change.reshape(-1, 3)
    assert np.allclose(per_channel.std(axis=0), 102 / np.sqrt(12), atol=0.5)
    assert np.abs(np.corrcoef(per_channel.T)[np.triu_indices(3, 1)]).max() < 0.02


def test_add_noise_saturates_at_both_ends():
    """Near black and near white the change is clipped, not wrapped: from 5 (or 250) a change of
    -5 or less (5 or more) lands on 0 (255), 46.5 of the 102 units of the rate's range."""
    for value, end in ((5, 0), (250, 255)):
        out = get_mr("MR3").transform_batch(np.full((4, 120, 160, 3), value, np.uint8), np.random.default_rng(1)).astype(int)
        assert out.min() >= max(0, value - 51) and out.max() <= min(255, value + 51)
        assert abs((out == end).mean() - 46.5 / 102) < 0.01


def test_blur_is_a_1x5_mean():
    """OpenCV's ksize is (width, height): (1, 5) averages 5 vertically adjacent pixels."""
    image = RNG.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    out = get_mr("MR4").transform(image, None).astype(float)
    values = image.astype(float)
    expected = sum(values[i:120 - 4 + i] for i in range(5)) / 5
    assert np.abs(out[2:-2] - expected).max() <= 0.5 + 1e-9


@pytest.mark.parametrize("shape", [(6, 79, 40, 3), (1, 12, 16, 3), (5, 3, 7, 3), (3, 1, 4, 3), (4, 4, 6, 3), (2, 5, 5, 3)])
def test_blur_of_a_batch_is_each_frame_blurred_alone(shape):
    """The batch is blurred as one tall image; each frame's top and bottom rows must still get the
    frame's own border, even when the frame is shorter than the kernel."""
    frames = RNG.integers(0, 256, shape, dtype=np.uint8)
    expected = np.stack([cv2.blur(frame, (1, 5)) for frame in frames])
    assert np.array_equal(get_mr("MR4").transform_batch(frames, None), expected)


def test_flip_and_its_output_relation():
    image = RNG.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    mr5 = get_mr("MR5")
    assert np.array_equal(mr5.transform(image, None), image[:, ::-1])
    assert mr5.expected(np.array([0.3, -1.0])).tolist() == [-0.3, 1.0]
    assert get_mr("MR1").expected(np.array([0.3])).tolist() == [0.3]
    with pytest.raises(MarmotError, match="unknown metamorphic relation 'MR9'"):
        get_mr("MR9")


def test_ar_filter_by_hand():
    harmonic = sum(1 / (i + 1) for i in range(10))
    impulse = ar_filter([1.0] + [0.0] * 14)
    assert np.allclose(impulse[:10], [1 / (t + 1) / harmonic for t in range(10)]) and np.allclose(impulse[10:], 0)
    assert np.allclose(ar_filter(np.ones(12)), [sum(1 / (i + 1) for i in range(min(t + 1, 10))) / harmonic for t in range(12)])
    assert np.allclose(ar_filter([2.0, 4.0], k=2), [2 / 1.5, (4 + 2 / 2) / 1.5])


def test_thresholds():
    episodes = [np.array([0.1, 0.5, 0.2]), np.array([0.3, 0.4])]
    assert paper_threshold(episodes) == pytest.approx(0.55)
    assert paper_threshold(episodes, margin=1.0) == pytest.approx(0.5)
    samples = [np.random.default_rng(2).gamma(2.0, 0.5, 20000)]
    assert gamma_threshold(samples, 0.05) == pytest.approx(np.quantile(samples[0], 0.95), rel=0.03)
    assert false_alarm_threshold(samples, 0.01) == pytest.approx(np.quantile(samples[0], 0.99))


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A run's model folder with untrained models: enough to exercise every monitor."""
    root = tmp_path_factory.mktemp("models")
    torch.manual_seed(0)
    index = []
    for name, role, model in [("leorover-dnn", "driving", LeoRoverNet(LeoRoverConfig())),
                              ("leorover-dnn-ensemble-1", "ensemble_member", LeoRoverNet(LeoRoverConfig())),
                              ("leorover-dnn-ensemble-2", "ensemble_member", LeoRoverNet(LeoRoverConfig())),
                              ("leorover-dnn-mcdropout", "mcdropout", LeoRoverNet(LeoRoverConfig(mc_dropout=True))),
                              *[(f"selforacle-{k.lower()}", "autoencoder", SelfOracleAutoencoder(LEOROVER.autoencoder_config(k)))
                                for k in ("SAE", "DAE", "CAE", "VAE")]]:
        model.save_pretrained(root / name)
        index.append({"name": name, "role": role, "belongs_to": None if role == "driving" else "leorover-dnn",
                      "kind": getattr(model.config, "kind", None)})
    (root / "index.json").write_text(json.dumps(index))
    return root


@pytest.mark.parametrize("name", [*MONITOR_NAMES, "tape_monitor:build"])
def test_online_and_offline_scores_agree(models, name):
    frames = road_frames()
    monitor = build_monitor(name, MonitorContext(models))
    offline = monitor.score(frames, seed=7, batch_size=10)
    monitor.start_episode(7)
    online = np.array([monitor.score_frame(f) for f in frames])
    assert offline.shape == (len(frames),) and np.isfinite(offline).all()
    assert np.allclose(online, offline, rtol=1e-5, atol=1e-7)
    again = monitor.score(frames, seed=7)
    assert np.allclose(again, offline, rtol=1e-5, atol=1e-7)


def test_all_mrs_in_one_call_match_the_single_monitors(models):
    frames = road_frames(8)
    suite = MetamorphicSuite(build_monitor("MR1", MonitorContext(models)).suite.model, [get_mr(f"MR{i}") for i in range(1, 6)])
    together = suite.score(frames, seed=3, batch_size=3)
    for i in range(5):
        single = build_monitor(f"MR{i + 1}", MonitorContext(models))
        single.start_episode(3)
        assert single.score_batch(frames[:2]).shape == (2,)  # one score per frame, whatever the monitor
        assert np.allclose(together[f"MR{i + 1}"], single.score(frames, seed=3), rtol=1e-5, atol=1e-7)


def test_mc_dropout_passes_differ_and_reset_per_episode(models):
    monitor = build_monitor("MCDropout", MonitorContext(models))
    frames = road_frames(4)
    assert (monitor.score(frames, seed=1) > 0).all()
    assert not np.allclose(monitor.score(frames, seed=1), monitor.score(frames, seed=2))


def test_mc_dropout_draws_fresh_masks_for_every_frame_whatever_the_batches(models):
    """As Keras' Dropout(training=True) in marmot and ThirdEye: the same image twice in an episode
    gets other masks, so another score; online and in batches of any size a frame scores the same."""
    monitor = build_monitor("MCDropout", MonitorContext(models))
    frames = np.repeat(road_frames(1), 9, axis=0)
    offline = monitor.score(frames, seed=5)
    assert len(np.unique(offline)) == len(frames)
    assert np.allclose(monitor.score(frames, seed=5, batch_size=4), offline, rtol=1e-5, atol=1e-7)
    monitor.start_episode(5)
    online = [monitor.score_frame(frame) for frame in frames]
    assert np.allclose(online, offline, rtol=1e-5, atol=1e-7)


def test_mc_dropout_drops_each_element_with_its_rate():
    rng = np.random.default_rng(0)
    for p in (0.05, 0.5, 0.9):
        drops = mc_dropout.dropped(400_000, p, rng)
        assert abs(len(drops) / 400_000 - p) < 0.003 and (np.diff(drops) > 0).all() and 0 <= drops[0] and drops[-1] < 400_000
    gaps = np.diff(mc_dropout.dropped(400_000, 0.05, rng))  # a Bernoulli process: geometric gaps, mean 1 / p
    assert abs(gaps.mean() - 20) < 0.3 and abs((gaps == 1).mean() - 0.05) < 0.005
    assert len(mc_dropout.dropped(10, 0.0, rng)) == 0 and list(mc_dropout.dropped(10, 1.0, rng)) == list(range(10))
    first = mc_dropout.dropped(1000, 0.05, mc_dropout.frame_generator(3, 7))
    assert np.array_equal(first, mc_dropout.dropped(1000, 0.05, mc_dropout.frame_generator(3, 7)))
    assert not np.array_equal(first, mc_dropout.dropped(1000, 0.05, mc_dropout.frame_generator(3, 8)))


def test_mc_dropout_is_the_spread_of_its_thinned_networks(models, monkeypatch):
    """Pass p of frame f is the network with every dropout's output times its p-th mask, drawn from
    frame f's generator layer after layer, in the layer's memory order (a channels-last map's
    (H, W, C)); however the monitor lays the passes out, each pass computed on its own agrees."""
    monkeypatch.setattr(mc_dropout, "bf16_supported", lambda: False)  # the reference below runs in fp32
    monitor = build_monitor("MCDropout", MonitorContext(models))
    model, frames = monitor.model, road_frames(12)
    scores = monitor.score(frames, seed=4)
    dropouts = [m for m in model.modules() if isinstance(m, torch.nn.Dropout)]
    x, layouts = model.preprocess(frames), {}

    def forward(inputs, hook):
        handles = [d.register_forward_hook(hook) for d in dropouts]
        with torch.no_grad():
            out = model.eval()(inputs)[:, model.steering_index]
        for handle in handles:
            handle.remove()
        return out

    def record_layout(module, inputs, output):
        shape = tuple(output.shape[1:])
        last = output.dim() == 4 and output.is_contiguous(memory_format=torch.channels_last)
        layouts[module] = (shape[1], shape[2], shape[0]) if last else shape, last

    forward(x[:1], record_layout)
    spreads = []
    for f in range(len(frames)):
        generator, masks = mc_dropout.frame_generator(4, f), {}
        for d in dropouts:
            memory, last = layouts[d]
            mask = torch.full((monitor.passes * int(np.prod(memory)),), 1 / (1 - d.p))
            mask[torch.from_numpy(mc_dropout.dropped(len(mask), d.p, generator))] = 0
            mask = mask.view(monitor.passes, *memory)
            masks[d] = mask.permute(0, 3, 1, 2) if last else mask
        passes = [forward(x[f:f + 1], lambda module, inputs, output, p=p: output * masks[module][p]) for p in range(monitor.passes)]
        spreads.append(torch.cat(passes).std(unbiased=False).item())
    assert np.allclose(scores, spreads, rtol=1e-4, atol=1e-6)


def test_live_monitor_raises_alarms_through_the_callback(models):
    alarms = []
    live = LiveMonitor(build_monitor("tape_monitor:build", MonitorContext(models)), threshold=0.5,
                       on_alarm=lambda frame, value: alarms.append(frame))
    live.start_episode(0)
    blank = np.full((120, 160, 3), 200, np.uint8)  # no tape in view
    results = [live.step(f) for f in [*road_frames(3), blank, blank, blank, blank]]
    filtered = ar_filter([r[0] for r in results])
    assert np.allclose([r[1] for r in results], filtered)
    assert alarms == [i for i, value in enumerate(filtered) if value > 0.5] and alarms


def test_errors_name_the_monitor_and_episode(models):
    context = MonitorContext(models)
    with pytest.raises(MarmotError, match="unknown monitor 'MR6'"):
        build_monitor("MR6", context)
    with pytest.raises(MarmotError, match="cannot import factory"):
        build_monitor("no_such_package.mod:factory", context)
    with pytest.raises(MarmotError, match="cannot import factory"):
        build_monitor("tape_monitor:missing", context)
    with pytest.raises(ValueError, match="expected uint8 array of shape"):
        build_monitor("MR1", context).score(np.zeros((3, 120, 160, 3), np.float32))
    monitor = build_monitor("MR1", context)
    with pytest.raises(MarmotError, match="monitor MR1, episode nominal-circuit-1/3: non-finite score at frame 1"):
        checked_scores(monitor.name, np.array([0.1, np.nan, 0.2]), 3, "nominal-circuit-1/3")
    with pytest.raises(MarmotError, match="2 scores|\\(2,\\) scores"):
        checked_scores(monitor.name, np.array([0.1, 0.2]), 3, "nominal-circuit-1/3")


def test_a_model_returning_nan_is_caught(models):
    monitor = build_monitor("Ensemble", MonitorContext(models))
    with torch.no_grad():
        monitor.members[0].linear_head.bias.fill_(float("nan"))
        monitor.members[0].angular_head.bias.fill_(float("nan"))
    frames = road_frames(3)
    with pytest.raises(MarmotError, match="monitor Ensemble, episode e1: non-finite score at frame 0"):
        checked_scores(monitor.name, monitor.score(frames), len(frames), "e1")


def test_bench_monitors_reports_every_key_of_spec_12():
    """The keys only, from a tiny run: speed itself is measured by `marmot bench`, never in tests."""
    from marmot_hub.bench import bench_monitors

    result = bench_monitors(LEOROVER, frames=4, rounds=1)
    assert {"driving_model_online_ms", "mr_all_online_ms", "mr_all_online_floor_ms", "mr_frame_loop_fps",
            "mr_all_offline_fps"} <= set(result)
    assert list(result["monitors"]) == list(MONITOR_NAMES)
    for row in result["monitors"].values():
        assert row["online_ms"] > 0 and row["offline_fps"] > 0 and row["rss_mb"] > 0


def test_monitor_names_are_the_registrations():
    assert MONITOR_NAMES == tuple(BUILT_IN) == ("MR1", "MR2", "MR3", "MR4", "MR5", "SelfOracle-SAE", "SelfOracle-DAE",
                                                "SelfOracle-CAE", "SelfOracle-VAE", "Ensemble", "MCDropout")


def test_a_cropping_model_gets_the_follow_ups_of_whole_frames():
    """Dave-2 reads rows 60..135 only: the suite transforms those (with blur's two rows around
    them), and the model sees what the whole transformed frame gives it; the random MR3 is the same
    online as offline, whatever the batches."""
    torch.manual_seed(0)
    dave2 = get_case_study("dave2")
    model = build_model(dave2.driving_config()).eval()
    assert model.input_rows == (60, 135)
    frames = RNG.integers(0, 256, (40, 160, 320, 3), dtype=np.uint8)
    source = model.predict(frames)[:, 0]
    names = ["MR1", "MR2", "MR4", "MR5"]
    scores = MetamorphicSuite(model, [get_mr(n) for n in names]).score(frames, seed=1, batch_size=33)
    for name in names:
        relation = get_mr(name)
        whole = model.predict(relation.transform_batch(frames, None))[:, 0]
        assert np.allclose(scores[name], np.abs(relation.expected(source) - whole), rtol=1e-5, atol=1e-6)
    noise = MetamorphicSuite(model, [get_mr("MR3")])
    offline = noise.score(frames, seed=2, batch_size=64)["MR3"]
    noise.start_episode(2)
    online = np.concatenate([noise.score_all(frames[i:i + 5])[:, 0] for i in range(0, 40, 5)])
    assert np.allclose(online, offline, rtol=1e-5, atol=1e-7) and offline.max() > 0
