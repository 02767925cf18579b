"""`marmot bench ...`: micro-benchmarks printed as JSON (speed is measured here, never in tests)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm


def _rate(count: int, fn) -> float:
    start = time.perf_counter()
    fn()
    return round(count / (time.perf_counter() - start), 1)


def bench_sim(case, frames: int = 3000) -> dict:
    """Render, anomaly and end-to-end recording throughput of a case study's world on one core."""
    from marmot_hub.datasets import EpisodeAnnotation, EpisodeWriter
    from marmot_hub.sim.corruptions import corrupt

    cv2.setNumThreads(1)
    world, track = case.world, case.evaluation_tracks[0]
    circuit, renderer = world.build_world(world.scenario(track))
    rng = np.random.default_rng(0)
    poses = [circuit.pose_at(s) for s in np.linspace(0, circuit.length, frames, endpoint=False)]
    renderer.render(poses[0], rng)
    result = {"render_fps": _rate(frames, lambda: [renderer.render(p, rng) for p in poses])}
    if "external_filter" in case.anomaly_kinds:
        images = [renderer.render(p, rng) for p in poses[::15]]
        result["corruption_fps"] = {
            kind: _rate(len(images), lambda kind=kind: [corrupt(im, kind, 3, rng) for im in images])
            for kind in case.anomaly_kinds["external_filter"]
        }
    if world.weather_kinds:  # weather is rendered in the world: each kind's render rate over the run's clock
        result["weather_render_fps"] = {}
        for kind in world.weather_kinds:
            _, weathered = world.build_world(world.scenario(track, [kind]))
            weathered.render(poses[0], rng)
            result["weather_render_fps"][kind] = _rate(
                frames, lambda r=weathered: [r.render(p, rng, i / case.fps) for i, p in enumerate(poses)])
    scenario = world.scenario(track, laps=1.0)
    episode = world.run_episode(scenario, world.expert(), 0)
    result["episode_fps"] = _rate(episode.num_frames, lambda: world.run_episode(scenario, world.expert(), 0))
    annotation = EpisodeAnnotation(case.name, "bench", track, episode.num_frames, "expert", 0)
    with tempfile.TemporaryDirectory() as tmp:
        with EpisodeWriter(Path(tmp) / "warm", "marmot/warm", case, world.state_names) as writer:  # imports lerobot once
            writer.add_episode({k: v[:2] for k, v in episode.frames.items()}, annotation, "warm")

        def record():
            with EpisodeWriter(Path(tmp) / "bench", "marmot/bench", case, world.state_names) as writer:
                writer.add_episode(world.run_episode(scenario, world.expert(), 0).frames, annotation, "bench")
        result["record_fps"] = _rate(episode.num_frames, record)
    result["frames_per_episode"] = episode.num_frames
    return result


def bench_record(case, episodes: int = 60, window: int = 10, laps: float = 0.25) -> dict:
    """Seconds per episode written into one dataset, the first `window` episodes against the last
    (`record_episode_growth` = last / first; flat cost is 1): with one EpisodeWriter, and reopened
    with resume before every episode (an interrupted recording resumed). The same drive of `laps`
    laps is written every time, so only the writer's cost is timed."""
    from marmot_hub.datasets import EpisodeAnnotation, EpisodeWriter

    world, track = case.world, case.evaluation_tracks[0]
    episode = world.run_episode(world.scenario(track, laps=laps), world.expert(), 0)
    annotation = EpisodeAnnotation(case.name, "bench", track, episode.num_frames, "expert", 0)
    result = {"episodes": episodes, "frames_per_episode": episode.num_frames}
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ("one_writer", "resumed"):
            root, seconds = Path(tmp) / mode, []
            writer = EpisodeWriter(root, f"marmot/{mode}", case, world.state_names)
            for i in tqdm(range(episodes), desc=f"bench record ({mode})", unit="episode", leave=False):
                start = time.perf_counter()
                if mode == "resumed" and i:
                    writer = EpisodeWriter(root, f"marmot/{mode}", case, world.state_names, resume=True)
                writer.add_episode(episode.frames, annotation, "bench")
                seconds.append(time.perf_counter() - start)
            first, last = np.mean(seconds[:window]), np.mean(seconds[-window:])
            result[mode] = {"first_s_per_episode": round(float(first), 3), "last_s_per_episode": round(float(last), 3),
                            "record_episode_growth": round(float(last / first), 3)}
    return result


def _frames(case, count: int) -> np.ndarray:
    """`count` camera frames around the case study's first evaluation track."""
    rng, world = np.random.default_rng(0), case.world
    circuit, renderer = world.build_world(world.scenario(case.evaluation_tracks[0]))
    return np.stack([renderer.render(circuit.pose_at(s), rng) for s in np.linspace(0, circuit.length, count, endpoint=False)])


def bench_train(case, batches: int = 20) -> dict:
    """Training images/s of every model family of a case study on rendered frames with random labels
    (the zoo's own loop settings)."""
    import torch

    from marmot_hub.models import AUTOENCODERS, build_model
    from marmot_hub.models.hub import bf16_supported
    from marmot_hub.training.trainer import FitConfig, fit

    cfg = FitConfig()
    n = cfg.batch_size * batches
    frames = _frames(case, n)
    labels = torch.from_numpy(np.random.default_rng(0).normal(0, 0.3, (n, len(case.action_names))).astype(np.float32))
    families = {"driving": case.driving_config(), "mcdropout": case.driving_config(mc_dropout=True),
                **{f"selforacle-{k.lower()}": case.autoencoder_config(k) for k in AUTOENCODERS}}
    one_epoch = FitConfig(epochs=2, val_fraction=0.05, patience=99)
    result = {"batch_size": cfg.batch_size, "bf16_autocast": bf16_supported(), "torch_threads": torch.get_num_threads()}
    for name, config in families.items():
        model = build_model(config)
        x, y = model.preprocess(frames), labels if model.drives else None
        result[f"{name}_images_per_s"] = round(fit(model, type(model).training_loss, x, y, one_epoch, 0,
                                                   f"bench {name}").images_per_second, 1)
    return result


RATIO_PAIRS = 4  # per round: timings of the driving model, each followed by one MR's


def bench_monitors(case, frames: int = 200, rounds: int = 5) -> dict:
    """Per-frame cost of the driving model and of every monitor (paper RQ3), untrained models.

    online_ms: one frame at a time, the monitor's whole cost (the source inference included), with
    its CPU % (of one core) and the process's resident memory then;
    offline_fps: a whole recorded episode in batches, reusing the driving model's recorded outputs
    (the dataset's `action`) as MR sources; driving_model_offline_fps: the driving model's batched
    `predict` on the same frames (its preprocessing included), the floor of an MR's offline cost (one
    follow-up pass per frame), and per MR offline_over_forward, the ratio of the two; mr_frame_loop_fps: one MR scored frame by frame with
    separate source and follow-up inferences, as the reference scripts do; mr_all_offline_fps:
    frames/s of all five MRs scored offline in one call (compare with mr_frame_loop_fps / 5, the
    reference loop running the five monitors in turn); mr_all_online_floor_ms: one `predict` of a
    batch of the frame and as many copies as there are relations, what scoring all of them online
    costs at the least (the transforms free). The report is about ratios, and the host's
    load drifts: every timing runs once per round, all of them interleaved, and the best of the
    rounds is kept (as timeit does). offline_over_forward is the median ratio of RATIO_PAIRS x
    rounds pairs, each an MR's offline timing right after the driving model's, which a burst of
    load on the host moves less than a ratio of two bests.
    """
    import resource

    import torch

    from marmot_hub.models import AUTOENCODERS, build_model
    from marmot_hub.monitors import MONITOR_NAMES, RELATIONS, Ensemble, MCDropout, MetamorphicMonitor, MetamorphicSuite, SelfOracle
    from marmot_hub.monitors.cost import online_cost

    torch.manual_seed(0)
    images = _frames(case, frames)
    driving = build_model(case.driving_config()).eval()
    monitors = {name: MetamorphicMonitor(driving, relation) for name, relation in RELATIONS.items()}
    monitors.update({f"SelfOracle-{k}": SelfOracle(build_model(case.autoencoder_config(k)).eval(), f"SelfOracle-{k}")
                     for k in AUTOENCODERS})
    monitors["Ensemble"] = Ensemble([build_model(case.driving_config()).eval() for _ in range(10)])
    monitors["MCDropout"] = MCDropout(build_model(case.driving_config(mc_dropout=True)).eval())
    assert list(monitors) == list(MONITOR_NAMES)
    suite = MetamorphicSuite(driving, list(RELATIONS.values()))
    relation, loop_rng, steering = RELATIONS["MR1"], np.random.default_rng(0), driving.steering_index

    def reference_loop(im):  # source and follow-up each through the model on their own
        source = driving.predict(im[None])[0, steering]
        follow = driving.predict(relation.transform(im, loop_rng)[None])[0, steering]
        return abs(relation.expected(source) - follow)

    recorded = driving.predict(images)
    batch = 1 + len(RELATIONS)  # the source and every follow-up
    online = {"driving": (None, lambda im: driving.predict(im[None])), "mr_all": (suite, lambda im: suite.score_all(im[None])),
              "floor": (None, lambda im: driving.predict(np.repeat(im[None], batch, axis=0))), "loop": (None, reference_loop),
              **{name: (monitor, monitor.score_frame) for name, monitor in monitors.items()}}
    for monitor in (suite, *monitors.values()):
        monitor.score(images[:8], recorded[:8])  # warm-up
    offline = {"driving": lambda: driving.predict(images),
               **{key: (lambda m=monitor: m.score(images, recorded)) for key, monitor in {"mr_all": suite, **monitors}.items()}}
    best_online, best_offline, pair_ratios = {}, {}, {}
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for _ in range(rounds):
        for key, (monitor, step) in online.items():
            if monitor is not None:
                monitor.start_episode(0)
            cost = online_cost(step, images[:50] if key == "MCDropout" else images)
            if key not in best_online or cost["ms_per_frame"] < best_online[key]["ms_per_frame"]:
                best_online[key] = cost
        for key, timed in offline.items():
            if key not in ("driving", *RELATIONS):  # those are timed in pairs below
                best_offline[key] = max(best_offline.get(key, 0.0), _rate(frames, timed))
        for _ in range(RATIO_PAIRS):  # each MR timed right after the driving model: one ratio per pair
            for name in RELATIONS:
                forward, scored = _rate(frames, offline["driving"]), _rate(frames, offline[name])
                pair_ratios.setdefault(name, []).append(scored / forward)
                for key, rate in (("driving", forward), (name, scored)):
                    best_offline[key] = max(best_offline.get(key, 0.0), rate)
    result = {"driving_model_online_ms": best_online["driving"]["ms_per_frame"],
              "driving_model_offline_fps": best_offline["driving"],
              "mr_all_online_ms": best_online["mr_all"]["ms_per_frame"],
              "mr_all_online_floor_ms": best_online["floor"]["ms_per_frame"],
              "mr_frame_loop_fps": round(1000 / best_online["loop"]["ms_per_frame"], 1),
              "mr_all_offline_fps": best_offline["mr_all"],
              "monitors": {name: {"online_ms": best_online[name]["ms_per_frame"], "offline_fps": best_offline[name],
                                  "cpu_percent": best_online[name]["cpu_percent"], "rss_mb": best_online[name]["rss_mb"],
                                  **({"offline_over_forward": round(float(np.median(pair_ratios[name])), 3)}
                                     if name in RELATIONS else {})}
                           for name in monitors},
              "rounds": rounds}
    result["cpu_percent"] = round(100 * (time.process_time() - cpu0) / (time.perf_counter() - wall0), 1)
    result["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    result["torch_threads"] = torch.get_num_threads()
    return result


def bench_serve(case, frames: int = 600, monitor: str = "MR5") -> dict:
    """Latency per frame through `marmot serve` (JPEG decode, the driving model, one MR monitor, the
    reply), measured by the simulator stand-in from telemetry sent to reply received, on an untrained
    model of the case study driving its first evaluation track; against the 30 FPS frame period."""
    import json

    import torch

    from marmot_hub.models import build_model
    from marmot_hub.udacity.client import drive_through_server, simulator_url
    from marmot_hub.udacity.server import ServeConfig, start_server

    world = case.world
    with tempfile.TemporaryDirectory() as tmp:
        models = Path(tmp) / "models"
        torch.manual_seed(0)
        build_model(case.driving_config()).save_pretrained(models / case.driving_model)
        (models / "index.json").write_text(json.dumps([{"name": case.driving_model, "role": "driving", "belongs_to": None}]))
        process, port = start_server(["--case-study", case.name, "--model", str(models / case.driving_model),
                                      "--monitor", monitor], Path(tmp) / "serve.log")
        try:
            drive = drive_through_server(simulator_url(port), world, world.scenario(case.evaluation_tracks[0], laps=5.0), 0,
                                         max_frames=frames)
        finally:
            process.terminate()
            process.wait(timeout=60)
    ms = drive.round_trip_ms[10:]  # the first frames warm torch up
    return {"frames": len(ms), "monitor": monitor, "round_trip_ms_median": round(float(np.median(ms)), 2),
            "round_trip_ms_p99": round(float(np.percentile(ms, 99)), 2), "round_trip_ms_max": round(float(ms.max()), 2),
            "frame_period_ms": round(1000 / case.fps, 2), "server_torch_threads": ServeConfig.torch_threads}
