"""Recordings round-trip losslessly through lerobot, resume after a crash, and are deterministic."""
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from marmot_hub.case_studies import get_case_study
from marmot_hub.datasets import (
    ANNOTATIONS,
    EpisodeAnnotation,
    EpisodeWriter,
    completed_episodes,
    load_dataset,
    read_episodes,
    read_frames,
)

STATE = ["x", "y", "heading"]
LEOROVER = get_case_study("leorover")


def make_frames(seed, n=15):
    rng = np.random.default_rng(seed)
    return {
        "image": rng.integers(0, 256, (n, 120, 160, 3), dtype=np.uint8),
        "state": rng.standard_normal((n, len(STATE))).astype(np.float32),
        "action": rng.uniform(-2, 2, (n, 2)).astype(np.float32),
        "anomaly": rng.random(n) < 0.5,
        "oob": np.arange(n) >= n - 3,
    }


def annotation(seed):
    return EpisodeAnnotation("leorover", "nominal", "circuit-1", 15, "leorover-dnn", np.int64(seed), oob_frame=12)


def write(root, seeds, **kw):
    with EpisodeWriter(root, "marmot/test", LEOROVER, STATE, **kw) as w:
        for s in seeds:
            w.add_episode(make_frames(s), annotation(s), "drive one lap")
    return w


def assert_matches(ds, episodes):
    """Every frame of every episode comes back bit-exact (images through PNG, lossless)."""
    assert ds.num_episodes == len(episodes) and ds.fps == 10
    assert len(ds) == sum(len(f["action"]) for f in episodes)
    i = 0
    for e, frames in enumerate(episodes):
        for t in range(len(frames["action"])):
            item = ds[i]
            assert int(item["episode_index"]) == e and int(item["frame_index"]) == t
            image = (item["observation.images.front"].numpy() * 255).round().astype(np.uint8).transpose(1, 2, 0)
            np.testing.assert_array_equal(image, frames["image"][t])
            np.testing.assert_array_equal(item["action"].numpy(), frames["action"][t])
            np.testing.assert_array_equal(item["observation.state"].numpy(), frames["state"][t])
            assert bool(item["anomaly"]) == frames["anomaly"][t] and bool(item["oob"]) == frames["oob"][t]
            i += 1


def test_features_declare_bool_flags_and_names():
    f = LEOROVER.features(STATE)
    assert f["observation.images.front"]["dtype"] == "image"
    assert f["observation.state"]["names"] == STATE and f["action"]["names"] == ["linear", "angular"]
    assert f["anomaly"]["dtype"] == f["oob"]["dtype"] == "bool"


def test_round_trip_is_lossless_and_annotated(tmp_path):
    root = tmp_path / "ds"
    w = write(root, [1, 2])
    assert w.num_episodes == 2
    assert_matches(load_dataset(root), [make_frames(1), make_frames(2)])
    eps = read_episodes(root)
    assert [e["episode_index"] for e in eps] == [0, 1] and eps[0]["seed"] == 1 and eps[1]["oob_frame"] == 12
    assert completed_episodes(root) == 2 and completed_episodes(tmp_path / "none") == 0
    with pytest.raises(FileExistsError, match="ds"):
        EpisodeWriter(root, "marmot/test", LEOROVER, STATE)
    assert write(root, [3], overwrite=True).num_episodes == 1


def test_resume_appends(tmp_path):
    root = tmp_path / "ds"
    write(root, [1])
    w = write(root, [2], resume=True)
    assert w.num_episodes == 2 and len(read_episodes(root)) == 2
    assert_matches(load_dataset(root), [make_frames(1), make_frames(2)])


def test_folders_committed_before_commits_listed_their_files_still_load_and_resume(tmp_path):
    """A dataset written before checkpoints listed their parquet files (and their sha256): its files
    are read instead."""
    root = tmp_path / "ds"
    write(root, [1, 2])
    doc = json.loads((root / ANNOTATIONS).read_text())
    assert doc["checkpoint"]["files"] == sorted(f.relative_to(root).as_posix() for f in root.rglob("*.parquet")
                                                if f.parent.parent.name in ("data", "episodes"))
    del doc["checkpoint"]["files"], doc["checkpoint"]["sha256"]
    (root / ANNOTATIONS).write_text(json.dumps(doc))
    assert_matches(load_dataset(root), [make_frames(1), make_frames(2)])
    write(root, [3], resume=True)
    assert_matches(load_dataset(root), [make_frames(1), make_frames(2), make_frames(3)])


def test_a_missing_committed_file_is_named(tmp_path):
    root = tmp_path / "ds"
    write(root, [1, 2])
    lost = sorted((root / "data").rglob("*.parquet"))[0]
    lost.unlink()
    with pytest.raises(ValueError, match=f"{lost.name}: missing, but"):
        EpisodeWriter(root, "marmot/test", LEOROVER, STATE, resume=True)


def run_python(code, returncode=0, **env):
    """Run code in a fresh interpreter that can import these tests."""
    path = [os.path.dirname(__file__), *sys.path]
    script = (f"import os, sys\nfrom pathlib import Path\nsys.path[:0] = {path!r}\n"
              f"from test_recording import *\n{textwrap.dedent(code)}")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env={**os.environ, **env})
    assert proc.returncode == returncode, proc.stderr[-2000:]


def test_crash_before_finalize_keeps_committed_episodes(tmp_path):
    """The process dies after lerobot's save_episode, before finalize: parquet footers are missing."""
    root = tmp_path / "ds"
    run_python(f"""
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
        w = EpisodeWriter({str(root)!r}, "marmot/test", get_case_study("leorover"), STATE)
        w.add_episode(make_frames(1), annotation(1), "drive one lap")
        LeRobotDataset.finalize = lambda self: os._exit(3)
        w.add_episode(make_frames(2), annotation(2), "drive one lap")
    """, returncode=3)
    assert json.loads((root / "meta/info.json").read_text())["total_episodes"] == 2  # lerobot counted it
    assert completed_episodes(root) == 1
    with pytest.raises(ValueError, match="resume=True"):
        load_dataset(root)
    w = write(root, [3], resume=True)
    assert w.num_episodes == 2 and [e["seed"] for e in read_episodes(root)] == [1, 3]
    assert_matches(load_dataset(root), [make_frames(1), make_frames(3)])


def test_failure_inside_lerobot_rolls_back(tmp_path, monkeypatch):
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    root = tmp_path / "ds"
    write(root, [1])
    save = LeRobotDatasetMetadata.save_episode

    def broken(self, *args, **kw):
        save(self, *args, **kw)  # info.json and stats.json already count the episode
        raise OSError("disk full")

    monkeypatch.setattr(LeRobotDatasetMetadata, "save_episode", broken)
    w = EpisodeWriter(root, "marmot/test", LEOROVER, STATE, resume=True)
    with pytest.raises(OSError, match="disk full"):
        w.add_episode(make_frames(2), annotation(2), "another task")
    ds = load_dataset(root)
    assert_matches(ds, [make_frames(1)])
    assert list(ds.meta.tasks.index) == ["drive one lap"] and ds.meta.total_tasks == 1


def test_identical_input_gives_identical_files(tmp_path):
    """Also across processes: lerobot's stats.json order follows string hashing (PYTHONHASHSEED)."""
    write(tmp_path / "a", [1, 2])
    run_python(f"write(Path({str(tmp_path / 'b')!r}), [1, 2])", PYTHONHASHSEED="12345")
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert any(p.parts[0] == "data" for p in files) and any(p.as_posix() == ANNOTATIONS for p in files)
    for p in files:
        assert (tmp_path / "a" / p).read_bytes() == (tmp_path / "b" / p).read_bytes(), p


def test_frames_are_fast_pngs_embedded_in_batches_and_lerobot_is_left_as_found(tmp_path):
    """Frames are written at PNG_LEVEL (the zlib stream's FLEVEL bits say 'fastest') and embedded
    in batches, across more rows than one batch of `datasets.map` (1,000); lerobot's own writer
    functions are back in place afterwards."""
    import lerobot.datasets.dataset_writer as writer
    import lerobot.datasets.image_writer as image_writer
    import pyarrow.parquet as pq

    from marmot_hub.datasets.recording import PNG_LEVEL

    before = image_writer.write_image, writer.embed_images
    frames = make_frames(4, n=1003)
    frames["image"] = np.repeat(frames["image"][:1] // 4, len(frames["action"]), axis=0)  # small PNGs, fast test
    frames["image"][:, 0, 0] = np.arange(len(frames["action"]))[:, None] % 256  # every frame its own
    with EpisodeWriter(tmp_path / "ds", "marmot/test", LEOROVER, STATE) as w:
        w.add_episode(frames, EpisodeAnnotation("leorover", "nominal", "circuit-1", 1003, "leorover-dnn", 4), "drive")
    assert (image_writer.write_image, writer.embed_images) == before
    cells = pq.read_table(next((tmp_path / "ds").glob("data/**/*.parquet"))).column("observation.images.front").to_pylist()
    assert len(cells) == 1003 and PNG_LEVEL == 1
    for cell in (cells[0], cells[-1]):
        data = cell["bytes"]
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        idat = data.index(b"IDAT") + 4
        assert data[idat] == 0x78 and data[idat + 1] >> 6 == 0, "zlib header: FLEVEL 0 (fastest)"
    np.testing.assert_array_equal(read_frames(tmp_path / "ds")["image"], frames["image"])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """`datasets`' cache in this test's folder, to see what a write or read leaves there."""
    import datasets.config

    monkeypatch.setattr(datasets.config, "HF_DATASETS_CACHE", tmp_path / "hf-cache")
    return tmp_path / "hf-cache"


def test_writing_and_reading_leave_nothing_in_the_datasets_cache(tmp_path, cache):
    """`datasets` copies every parquet file lerobot opens into its cache and never removes the copy:
    writes and reads (in threads too) go through a scratch cache, gone once what was read is freed;
    read_frames keeps only the frames."""
    import datasets.config
    from concurrent.futures import ThreadPoolExecutor

    write(tmp_path / "ds", [1])
    write(tmp_path / "ds", [2], resume=True)
    frames = read_frames(tmp_path / "ds")
    assert not list(cache.iterdir())
    with ThreadPoolExecutor(2) as pool:
        opened = list(pool.map(lambda _: load_dataset(tmp_path / "ds"), range(3)))
    assert datasets.config.HF_DATASETS_CACHE == cache
    for ds in opened:
        assert_matches(ds, [make_frames(1), make_frames(2)])
    del opened, ds
    assert not list(cache.iterdir()) and not list(tmp_path.glob("**/*.arrow"))
    np.testing.assert_array_equal(frames["image"], np.concatenate([make_frames(1)["image"], make_frames(2)["image"]]))


def first_action(dataset):
    return dataset[0]["action"].numpy()


def test_a_loaded_dataset_pickles_to_a_spawned_process_and_leaves_nothing_once_freed(tmp_path, cache):
    """A DataLoader's spawned workers get the dataset pickled and reopen its tables by file name:
    the scratch cache keeps those files while the dataset lives, and removes them once it is freed."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    write(tmp_path / "ds", [1, 2])
    dataset, again = load_dataset(tmp_path / "ds"), load_dataset(tmp_path / "ds")
    assert dataset.hf_dataset.cache_files == again.hf_dataset.cache_files  # `datasets` reuses its copy
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:  # a worker that cannot unpickle breaks the pool
        assert np.array_equal(pool.submit(first_action, dataset).result(timeout=300), make_frames(1)["action"][0])
        del dataset
        assert np.array_equal(pool.submit(first_action, again).result(timeout=300), make_frames(1)["action"][0])  # the copy both share stays
    del again
    assert list(cache.iterdir()) == []


def test_a_dataset_freed_inside_the_scratch_lock_is_seen_to_after_it(tmp_path, cache):
    """A garbage collection while the scratch state is held can free a dataset: its finalizer must
    not wait for that lock (this thread holds it), and the dataset's copies go when it is let go."""
    from marmot_hub.datasets import recording

    write(tmp_path / "ds", [1])
    dataset = load_dataset(tmp_path / "ds")
    with recording._scratch_state():
        del dataset
        assert list(cache.glob("*/parquet/*"))
    assert list(cache.iterdir()) == []


HOLD_SCRATCH = """
import sys, time
import datasets.config
from marmot_hub.datasets.recording import _scratch_datasets_cache
with _scratch_datasets_cache():
    print(datasets.config.HF_DATASETS_CACHE, flush=True)
    time.sleep(600)
"""


def test_a_killed_process_scratch_folder_is_removed_by_the_next_one(tmp_path, cache):
    """A process killed inside a read or write leaves its scratch folder: the next process that opens
    one in that cache removes it, and leaves those of live processes alone. A folder's process is
    alive while it holds the folder's lock, wherever it runs, whatever its pid."""
    env = {**os.environ, "HF_DATASETS_CACHE": str(cache)}
    killed, live = (subprocess.Popen([sys.executable, "-c", HOLD_SCRATCH], stdout=subprocess.PIPE, text=True, env=env)
                    for _ in range(2))
    try:
        folders = [Path(p.stdout.readline().strip()) for p in (killed, live)]
        killed.kill()
        killed.wait()
        assert all(f.parent == cache and f.is_dir() for f in folders)
        write(tmp_path / "ds", [1])
        assert sorted(cache.iterdir()) == [folders[1]]
    finally:
        for p in (killed, live):
            p.kill()
            p.wait()


@pytest.mark.parametrize("field, bad", [
    ("image", np.zeros((15, 120, 160), np.uint8)),
    ("image", np.zeros((15, 120, 160, 3), np.float32)),
    ("state", np.zeros((15, 2), np.float32)),
    ("action", np.zeros((14, 2), np.float32)),
    ("anomaly", np.zeros(15, np.int64)),
    ("oob", None),
])
def test_bad_frames_raise_one_line(tmp_path, field, bad):
    w = EpisodeWriter(tmp_path / "ds", "marmot/test", LEOROVER, STATE)
    frames = make_frames(0)
    if bad is None:
        del frames[field]
    else:
        frames[field] = bad
    with pytest.raises(ValueError, match=field) as err:
        w.add_episode(frames, annotation(0), "drive one lap")
    assert "\n" not in str(err.value) and w.num_episodes == 0


def test_bad_annotation_and_foreign_folder(tmp_path):
    w = EpisodeWriter(tmp_path / "ds", "marmot/test", LEOROVER, STATE)
    with pytest.raises(ValueError, match="annotation: .*object"):
        w.add_episode(make_frames(0), EpisodeAnnotation("leorover", "nominal", "c", 15, object(), 0), "drive one lap")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "todo.txt").write_text("keep me")
    for kw in ({}, {"overwrite": True}, {"resume": True}):
        with pytest.raises(FileExistsError, match="not a dataset"):
            EpisodeWriter(tmp_path / "notes", "marmot/test", LEOROVER, STATE, **kw)
    assert (tmp_path / "notes" / "todo.txt").exists()


def test_corrupt_or_missing_annotations(tmp_path):
    with pytest.raises(FileNotFoundError, match="marmot_episodes"):
        read_episodes(tmp_path)
    (tmp_path / "meta").mkdir()
    (tmp_path / ANNOTATIONS).write_text("{not json")
    with pytest.raises(ValueError, match="marmot_episodes"):
        read_episodes(tmp_path)
