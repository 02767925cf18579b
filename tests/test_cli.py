"""`marmot` on the command line: recording, determinism, resume, and one-line errors (exit 2)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from marmot_hub.cli import main
from marmot_hub.datasets import read_episodes

ROOT = Path(__file__).resolve().parents[1]


def marmot(*args, cwd=None):
    """Run the real console entry point in a subprocess; returns (exit status, stdout, stderr)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.run([sys.executable, "-m", "marmot_hub.cli", *args], capture_output=True, text=True, cwd=cwd, env=env)
    return proc.returncode, proc.stdout, proc.stderr


def marmot_in_process(capfd, *args):
    """The same entry point called in this process, for the many error cases: (exit status, stdout,
    stderr) as `marmot` gives them, without a fresh interpreter importing torch for each (7 s)."""
    capfd.readouterr()
    try:
        status = main(list(args))
    except SystemExit as exc:  # argparse's own errors
        status = exc.code
    out, err = capfd.readouterr()
    return status, out, err


def error_line(stderr: str) -> str:
    lines = [line for line in stderr.replace("\r", "\n").splitlines()
             if line.strip() and "torchcodec" not in line.lower() and "%|" not in line]  # tqdm bars are progress, not errors
    assert len(lines) == 1, stderr
    return lines[0]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert main(["record", "--preset", "smoke", "--out", str(out), "--seed", "1"]) == 0
    return out


def test_record_smoke_gives_loadable_lerobot_datasets(smoke_run):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    for name in ("training-train-1", "training-train-2"):
        root = smoke_run / "datasets" / name
        ds = LeRobotDataset(f"marmot/{name}", root=root)
        assert ds.num_episodes >= 2 and ds.fps == 10
        assert ds.features["observation.images.front"]["shape"] == (120, 160, 3)
        assert ds.features["action"]["names"] == ["linear", "angular"]
        assert {"anomaly", "oob", "observation.state"} <= set(ds.features)
        item = ds[0]
        assert tuple(item["observation.images.front"].shape) == (3, 120, 160)
        episodes = read_episodes(root)
        assert [e["episode_index"] for e in episodes] == list(range(ds.num_episodes))
        assert all(e["group"] == "training" and e["oob_frame"] is None for e in episodes)
        assert sum(e["num_frames"] for e in episodes) == ds.num_frames


def parquet_bytes(run: Path) -> dict:
    return {p.relative_to(run).as_posix(): p.read_bytes() for p in sorted(run.glob("datasets/*/data/**/*.parquet"))}


def test_same_seed_identical_files_other_seed_different(smoke_run, tmp_path):
    assert main(["record", "--preset", "smoke", "--out", str(tmp_path / "same"), "--seed", "1"]) == 0
    assert main(["record", "--preset", "smoke", "--out", str(tmp_path / "other"), "--seed", "2"]) == 0
    first, same, other = parquet_bytes(smoke_run), parquet_bytes(tmp_path / "same"), parquet_bytes(tmp_path / "other")
    assert first and first == same
    assert first.keys() == other.keys() and all(first[k] != other[k] for k in first)
    for name in ("training-train-1", "training-train-2"):
        assert read_episodes(smoke_run / "datasets" / name) == read_episodes(tmp_path / "same" / "datasets" / name)


def test_existing_output_is_refused_unless_overwrite(smoke_run, tmp_path):
    status, _, err = marmot("record", "--preset", "smoke", "--out", str(smoke_run))
    assert status == 2 and "exists" in error_line(err)
    out = tmp_path / "again"  # a finished recording, one of its files cut short and a stranger beside them
    shutil.copytree(smoke_run, out)
    cut = next(iter(sorted(out.glob("datasets/*/data/**/*.parquet"))))
    cut.write_bytes(cut.read_bytes()[:100])
    (out / "datasets" / "training-train-1" / "stale.txt").write_text("from an older run")
    assert main(["record", "--preset", "smoke", "--out", str(out), "--seed", "1", "--overwrite"]) == 0
    assert parquet_bytes(out) == parquet_bytes(smoke_run) and not (out / "datasets" / "training-train-1" / "stale.txt").exists()


def test_resume_completes_an_interrupted_recording(smoke_run, tmp_path):
    """A recording cut off after one episode resumes to exactly the uninterrupted result."""
    preset = tmp_path / "one.yaml"
    text = (ROOT / "datasets" / "leorover" / "smoke.yaml").read_text()  # the package's preset, through the top-level link
    preset.write_text(text.replace("episodes_per_circuit: 2", "episodes_per_circuit: 1"))
    out = tmp_path / "cut"
    assert main(["record", "--preset", str(preset), "--out", str(out), "--seed", "1"]) == 0
    assert len(read_episodes(out / "datasets" / "training-train-1")) == 1
    assert main(["record", "--preset", "smoke", "--out", str(out), "--seed", "1", "--resume"]) == 0
    for name in ("training-train-1", "training-train-2"):
        assert read_episodes(out / "datasets" / name) == read_episodes(smoke_run / "datasets" / name)


def test_drive_expert_json():
    status, out, _ = marmot("drive", "--model", "expert", "--circuit", "circuit-2", "--laps", "1", "--json")
    result = json.loads(out)
    assert status == 0 and result["laps_completed"] == 1 and result["oob"] is False and result["oob_frame"] is None


@pytest.mark.parametrize("args, needle", [
    (["record", "--preset", "nope", "--out", "{tmp}/x"], "unknown preset 'nope'"),
    (["drive", "--model", "expert", "--circuit", "circuit-9"], "unknown circuit 'circuit-9'"),
    (["drive", "--model", "expert", "--circuit", "circuit-1", "--anomaly", "smog:1"], "unknown anomaly 'smog'"),
    (["drive", "--model", "expert", "--circuit", "circuit-1", "--anomaly", "fog:11"], "severity 11.0 out of range"),
    (["record", "--preset", "{tmp}/bad.yaml", "--out", "{tmp}/y"], "unknown circuit 'moon'"),
    (["record", "--preset", "smoke", "--out", "/proc/marmot-run"], "not writable"),
    (["bench", "gpu"], "invalid choice"),
    (["drive", "--case-study", "mars", "--model", "expert", "--circuit", "circuit-1"], "unknown case study 'mars'; valid: dave2, leorover"),
    (["benchmark", "--case-study", "mars", "--preset", "smoke", "--out", "{tmp}/z"], "unknown case study 'mars'; valid: dave2, leorover"),
    (["drive", "--model", "{tmp}/no-model", "--circuit", "circuit-1"], "no such model folder"),
    (["drive", "--model", "expert", "--circuit", "circuit-1", "--mr", "MR9"], "unknown metamorphic relation 'MR9'"),
    (["calibrate", "--run", "{tmp}/empty", "--preset", "smoke"], "no model index"),
    (["mutate", "--run", "{tmp}/empty", "--preset", "smoke"], "no model index"),
    (["record", "--preset", "{tmp}/badcal.yaml", "--out", "{tmp}/w"], "calibration.placements: unknown ['bend']"),
    (["supervise", "--run", "{tmp}/no-run"], "no such run folder"),
    (["supervise", "--run", "{tmp}", "--scales", "0,1"], "expected comma-separated positive multiples"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capfd, args, needle):
    (tmp_path / "bad.yaml").write_text("training:\n  circuits: [moon]\n")
    (tmp_path / "badcal.yaml").write_text("calibration:\n  placements: [bend]\n")
    status, _, err = marmot_in_process(capfd, *[a.format(tmp=tmp_path) for a in args])
    assert status == 2
    assert needle in error_line(err)


def test_recorded_frames_replay_from_the_simulator(smoke_run):
    """An episode's stored frames and labels are exactly what the simulator gives for its seed."""
    from marmot_hub.case_studies import get_case_study
    from marmot_hub.datasets import load_dataset
    from marmot_hub.record import episode_seed, load_preset

    root = smoke_run / "datasets" / "training-train-2"
    annotation = read_episodes(root)[1]
    case = get_case_study("leorover")
    world, cfg = case.world, load_preset("smoke", case).training
    seed = episode_seed(1, "training-train-2", 1)
    assert annotation["seed"] == seed and annotation["case_study"] == "leorover"
    scenario = world.training_scenario(cfg, "train-2", np.random.default_rng(seed), 1)
    episode = world.run_episode(scenario, world.expert(cfg.perturb_rate), seed)
    ds = load_dataset(root)
    start = read_episodes(root)[0]["num_frames"]
    assert episode.num_frames == annotation["num_frames"]
    for t in (0, episode.num_frames // 2, episode.num_frames - 1):
        item = ds[start + t]
        image = (item["observation.images.front"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        assert np.array_equal(image, episode.frames["image"][t])
        assert np.allclose(item["action"].numpy(), episode.frames["action"][t])


def test_case_studies_lists_the_registry():
    status, out, _ = marmot("case-studies", "--json")
    dave2, leorover = json.loads(out)
    assert status == 0 and leorover["name"] == "leorover" and leorover["fps"] == 10
    assert leorover["image_shape"] == [120, 160, 3] and leorover["action_names"] == ["linear", "angular"]
    assert leorover["steering"] == "angular" and leorover["driving_model"] == "leorover-dnn"
    assert leorover["evaluation_tracks"] == ["circuit-1", "circuit-2"] and leorover["presets"] == ["paper", "quick", "smoke"]
    assert len(leorover["anomalies"]["external_filter"]) == 13 and len(leorover["anomalies"]["external_environmental"]) == 7
    assert dave2["name"] == "dave2" and dave2["fps"] == 30 and dave2["image_shape"] == [160, 320, 3]
    assert dave2["protocol"] == "per_oob_episode" and dave2["anomalies"] == {"external_environmental": ["rain", "fog", "snow", "daynight"]}


def test_a_run_remembers_its_case_study(smoke_run, tmp_path):
    """Every dataset's annotations and RUN/run.json name the case study; a run refuses another."""
    assert json.loads((smoke_run / "run.json").read_text()) == {"case_study": "leorover"}
    assert {e["case_study"] for e in read_episodes(smoke_run / "datasets" / "training-train-1")} == {"leorover"}
    (smoke_run / "run.json").write_text(json.dumps({"case_study": "dave9"}))
    try:
        status, _, err = marmot("record", "--preset", "smoke", "--out", str(smoke_run), "--resume")
        assert status == 2 and "unknown case study 'dave9'" in error_line(err)
    finally:
        (smoke_run / "run.json").write_text(json.dumps({"case_study": "leorover"}))


def test_a_preset_naming_a_corruption_as_an_environmental_anomaly_is_refused(tmp_path):
    (tmp_path / "env.yaml").write_text('evaluation:\n  circuits: [circuit-1]\n  external_environmental:\n    misbehaving: ["fog:3"]\n')
    status, _, err = marmot("record", "--preset", str(tmp_path / "env.yaml"), "--out", str(tmp_path / "run"))
    assert status == 2 and "external_environmental.misbehaving: unknown environmental anomaly 'fog'" in error_line(err)
