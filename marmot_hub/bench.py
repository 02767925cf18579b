"""`marmot bench ...`: micro-benchmarks printed as JSON (speed is measured here, never in tests)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


REPEATS = 3  # the frame loop and the offline passes are short: the best of a few runs, as timeit does


def _rate(count: int, fn) -> float:
    start = time.perf_counter()
    fn()
    return round(count / (time.perf_counter() - start), 1)


def bench_sim(frames: int = 3000) -> dict:
    """Render, corruption and end-to-end recording throughput on one core."""
    from marmot_hub.datasets import EpisodeWriter
    from marmot_hub.sim.corruptions import CORRUPTIONS, corrupt
    from marmot_hub.sim.drivers import Expert
    from marmot_hub.sim.episode import STATE_NAMES, Scenario, build_world, run_episode

    cv2.setNumThreads(1)
    circuit, renderer = build_world(Scenario("circuit-1"))
    rng = np.random.default_rng(0)
    poses = [circuit.pose_at(s) for s in np.linspace(0, circuit.length, frames, endpoint=False)]
    renderer.render(poses[0], rng)
    result = {"render_fps": _rate(frames, lambda: [renderer.render(p, rng) for p in poses])}
    images = [renderer.render(p, rng) for p in poses[::15]]
    result["corruption_fps"] = {
        kind: _rate(len(images), lambda kind=kind: [corrupt(im, kind, 3, rng) for im in images]) for kind in CORRUPTIONS
    }
    scenario = Scenario("circuit-1", laps=1.0)
    episode = run_episode(scenario, Expert(), seed=0)
    result["episode_fps"] = _rate(episode.num_frames, lambda: run_episode(scenario, Expert(), seed=0))
    with tempfile.TemporaryDirectory() as tmp:
        with EpisodeWriter(Path(tmp) / "warm", "marmot/warm", STATE_NAMES) as writer:  # imports lerobot once
            writer.add_episode({k: v[:2] for k, v in episode.frames.items()}, {}, "warm")

        def record():
            with EpisodeWriter(Path(tmp) / "bench", "marmot/bench", STATE_NAMES) as writer:
                writer.add_episode(run_episode(scenario, Expert(), seed=0).frames, {"group": "bench"}, "bench")
        result["record_fps"] = _rate(episode.num_frames, record)
    result["frames_per_episode"] = episode.num_frames
    return result


def bench_train(batches: int = 20) -> dict:
    """Training images/s of every model family on synthetic inputs (the zoo's own loop settings)."""
    import torch

    from marmot_hub.models import LeoRoverConfig, LeoRoverNet, SelfOracleAutoencoder, SelfOracleConfig
    from marmot_hub.models.hub import bf16_supported
    from marmot_hub.training.trainer import FitConfig, fit
    from marmot_hub.training.zoo import autoencoder_loss, driving_loss

    cfg = FitConfig()
    rng = np.random.default_rng(0)
    n = cfg.batch_size * batches
    masks = torch.from_numpy((rng.random((n, 1, 120, 160)) < 0.06).astype(np.uint8))
    labels = torch.from_numpy(rng.normal(0, 0.3, (n, 2)).astype(np.float32))
    yuv = torch.from_numpy(rng.integers(0, 256, (n, 3, 80, 160), dtype=np.uint8))
    families = {
        "driving": (LeoRoverNet(LeoRoverConfig()), driving_loss, masks, labels),
        "mcdropout": (LeoRoverNet(LeoRoverConfig(mc_dropout=True)), driving_loss, masks, labels),
        **{f"selforacle-{k.lower()}": (SelfOracleAutoencoder(SelfOracleConfig(kind=k)), autoencoder_loss, yuv, None)
           for k in ("SAE", "DAE", "CAE", "VAE")},
    }
    one_epoch = FitConfig(epochs=2, val_fraction=0.05, patience=99)
    result = {"batch_size": cfg.batch_size, "bf16_autocast": bf16_supported(), "torch_threads": torch.get_num_threads()}
    for name, (model, loss, x, y) in families.items():
        result[f"{name}_images_per_s"] = round(fit(model, loss, x, y, one_epoch, 0, f"bench {name}").images_per_second, 1)
    return result


def bench_monitors(frames: int = 200) -> dict:
    """Per-frame cost of the driving model and of every monitor (paper RQ3), untrained models.

    online_ms: one frame at a time, the monitor's whole cost (the source inference included), with
    its CPU % (of one core) and the process's resident memory then;
    offline_fps: a whole recorded episode in batches, reusing the driving model's recorded outputs
    (the dataset's `action`) as MR sources; mr_frame_loop_fps: one MR scored frame by frame with
    separate source and follow-up inferences, as the reference scripts do. Every timing is the
    best of REPEATS runs. mr_all_offline_fps: frames/s of all five MRs scored offline in one call
    (compare with mr_frame_loop_fps / 5, the reference loop running the five monitors in turn).
    """
    import resource

    import torch

    from marmot_hub.models import LeoRoverConfig, LeoRoverNet, SelfOracleAutoencoder, SelfOracleConfig
    from marmot_hub.monitors import MONITOR_NAMES, Ensemble, MCDropout, MetamorphicMonitor, SelfOracle, get_mr
    from marmot_hub.monitors.cost import online_cost

    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    from marmot_hub.sim.episode import Scenario, build_world

    circuit, renderer = build_world(Scenario("circuit-1"))
    images = np.stack([renderer.render(circuit.pose_at(s), rng) for s in np.linspace(0, circuit.length, frames, endpoint=False)])
    driving = LeoRoverNet(LeoRoverConfig()).eval()
    monitors = {f"MR{i}": MetamorphicMonitor(driving, [get_mr(f"MR{i}")]) for i in range(1, 6)}
    monitors.update({f"SelfOracle-{k}": SelfOracle(SelfOracleAutoencoder(SelfOracleConfig(kind=k)).eval(), f"SelfOracle-{k}")
                     for k in ("SAE", "DAE", "CAE", "VAE")})
    monitors["Ensemble"] = Ensemble([LeoRoverNet(LeoRoverConfig()).eval() for _ in range(10)])
    monitors["MCDropout"] = MCDropout(LeoRoverNet(LeoRoverConfig(mc_dropout=True)).eval())
    assert list(monitors) == list(MONITOR_NAMES)

    def best_cost(fn, frames_=images):
        return min((online_cost(fn, frames_) for _ in range(REPEATS)), key=lambda c: c["ms_per_frame"])

    def per_frame_ms(fn):
        return best_cost(fn)["ms_per_frame"]

    cpu0 = time.process_time()
    wall0 = time.perf_counter()
    result = {"driving_model_online_ms": per_frame_ms(lambda im: driving.predict(im[None]))}
    suite = MetamorphicMonitor(driving, [get_mr(f"MR{i}") for i in range(1, 6)])
    suite.start_episode(0)
    result["mr_all_online_ms"] = per_frame_ms(lambda im: suite.score_all(im[None]))
    relation, loop_rng = get_mr("MR1"), np.random.default_rng(0)

    def reference_loop(im):  # source and follow-up each through the model on their own
        source = driving.predict(im[None])[0, 1]
        follow = driving.predict(relation.transform(im, loop_rng)[None])[0, 1]
        return abs(relation.expected(source) - follow)

    result["mr_frame_loop_fps"] = round(1000 / per_frame_ms(reference_loop), 1)
    recorded = driving.predict(images)
    suite.score(images[:8], recorded[:8])
    result["mr_all_offline_fps"] = max(_rate(frames, lambda: suite.score(images, recorded)) for _ in range(REPEATS))
    result["monitors"] = {}
    for name, monitor in monitors.items():
        monitor.start_episode(0)
        cost = best_cost(monitor.score_frame, images[:50] if name == "MCDropout" else images)
        monitor.score(images[:8], recorded[:8])
        offline = max(_rate(frames, lambda: monitor.score(images, recorded)) for _ in range(REPEATS))
        result["monitors"][name] = {"online_ms": cost["ms_per_frame"], "offline_fps": offline,
                                    "cpu_percent": cost["cpu_percent"], "rss_mb": cost["rss_mb"]}
    result["cpu_percent"] = round(100 * (time.process_time() - cpu0) / (time.perf_counter() - wall0), 1)
    result["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    result["torch_threads"] = torch.get_num_threads()
    return result
