"""Driving episodes as LeRobot v3 datasets: lossless PNG frames in parquet, crash-safe appends.

lerobot 0.6 keeps its parquet writers open until `finalize()` but rewrites meta/info.json at every
`save_episode()`, so a process that dies mid-recording leaves footer-less parquet files and counts
that do not match: the folder no longer loads. So each episode gets its own resume -> save ->
finalize cycle and is then committed to meta/marmot_episodes.json, which holds the annotations and
a copy of lerobot's rewritten metadata as of that commit. A resume rolls a dead append back to it.
"""
from __future__ import annotations

import collections
import contextlib
import fcntl
import hashlib
import json
import os
import re
import shutil
import tempfile
import threading
import weakref
from pathlib import Path

import numpy as np
import pandas as pd
import datasets.utils
import pyarrow.parquet as pq

from marmot_hub.datasets.annotation import EpisodeAnnotation
from marmot_hub.errors import CorruptFile, one_line
from marmot_hub.faults import failpoint
from marmot_hub.files import sha256_file

ANNOTATIONS = "meta/marmot_episodes.json"
_IMAGE_THREADS = 2  # PNG-encoding threads: 1.4x faster on 2 cores; more threads or processes add nothing
_FIELDS = {"image": "observation.images.front", "state": "observation.state", "action": "action",
           "anomaly": "anomaly", "oob": "oob"}  # frames key -> LeRobot feature
SIDE_FIELDS = {"image_left": "observation.images.left", "image_right": "observation.images.right"}  # training data with side cameras


def _lerobot():
    """Imported on first use: lerobot pulls in torch, which read_episodes does not need."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    return LeRobotDataset


def _is_dataset(root: Path) -> bool:
    return (root / "meta" / "info.json").is_file()


# What a reader relies on in each episode's annotation: key -> accepted types (None: may be null).
_ANNOTATION_TYPES = {"episode_index": (int,), "num_frames": (int,), "case_study": (str,), "group": (str,),
                     "circuit": (str,), "driver": (str,), "seed": (int, None), "onset_frame": (int, None),
                     "oob_frame": (int, None), "anomaly": (str, None), "severity": (str, int, float, None)}
_INFO_TYPES = {"fps": (int, float), "total_episodes": (int,), "total_frames": (int,), "features": (dict,),
               "data_path": (str,)}  # lerobot's meta/info.json


_PARQUET = re.compile(r"(data|meta/episodes)/chunk-\d+/file-\d+\.parquet")  # where lerobot writes episodes' rows


def _check_types(file: Path, where: str, obj: dict, types: dict) -> None:
    """CorruptFile naming the first key of obj that is missing or of the wrong type."""
    for key, accepted in types.items():
        value = obj.get(key)
        if key not in obj or (value is None and None not in accepted) or (value is not None and (
                isinstance(value, bool) or not isinstance(value, tuple(t for t in accepted if t)))):
            names = " or ".join("null" if t is None else t.__name__ for t in accepted)
            raise CorruptFile(f"{file}: {where}{key!r} must be {names}, got {str(value)[:40] if key in obj else 'nothing'}")


def _read_json(file: Path, what: str, missing: Exception):
    """A JSON file's content; `missing` raised where it is absent, CorruptFile where unreadable."""
    try:
        return json.loads(file.read_text())
    except FileNotFoundError:
        raise missing from None
    except (OSError, ValueError) as e:
        raise CorruptFile(f"{file}: corrupt {what} ({e})") from None


def _read_doc(path: Path) -> dict:
    file = Path(path) / ANNOTATIONS
    doc = _read_json(file, "annotations file", FileNotFoundError(f"{file}: no episode annotations (not a marmot_hub recording?)"))
    eps = doc.get("episodes") if isinstance(doc, dict) else None
    if not (isinstance(eps, list) and isinstance(doc.get("repo_id"), str) and all(isinstance(e, dict) for e in eps)):
        raise CorruptFile(f"{file}: corrupt annotations file (needs 'repo_id' and a list of 'episodes')")
    for i, episode in enumerate(eps):
        _check_types(file, f"episode {i}: ", episode, _ANNOTATION_TYPES)
    if [e["episode_index"] for e in eps] != list(range(len(eps))):
        raise CorruptFile(f"{file}: episodes must be numbered 0..{len(eps) - 1} in order")
    ckpt = doc.get("checkpoint")
    if not isinstance(ckpt, dict):
        raise CorruptFile(f"{file}: corrupt annotations file (no checkpoint to resume from)")
    _check_types(file, "checkpoint: ", ckpt, {"info": (dict,), "stats": (dict, None), "tasks": (list,)})
    files, digests = ckpt.get("files", []), ckpt.get("sha256", {})
    if not (isinstance(files, list) and all(isinstance(f, str) and _PARQUET.fullmatch(f) for f in files)
            and isinstance(digests, dict) and set(digests) <= set(files) and all(isinstance(v, str) for v in digests.values())):
        raise CorruptFile(f"{file}: checkpoint 'files' must list the dataset's parquet files and 'sha256' their digests")
    return doc


def _read_info(root: Path) -> dict:
    file = Path(root) / "meta" / "info.json"
    info = _read_json(file, "metadata", CorruptFile(f"{file}: missing (not a LeRobot dataset)"))
    if not isinstance(info, dict):
        raise CorruptFile(f"{file}: expected a JSON object")
    _check_types(file, "", info, _INFO_TYPES)
    return info


def read_episodes(path: Path) -> list[dict]:
    """The per-episode annotations of a recorded dataset folder, sorted by episode_index."""
    return sorted(_read_doc(path)["episodes"], key=lambda e: e["episode_index"])


def completed_episodes(path: Path) -> int:
    """Committed episodes of a folder, 0 where there is no dataset yet: where a resumed recording goes on."""
    return len(_read_doc(path)["episodes"]) if _is_dataset(Path(path)) else 0


def check_dataset(path: Path) -> dict:
    """The folder's annotations after checking everything a reader relies on, without decoding a
    frame: annotations and lerobot's info.json well-typed, no unfinished episode, every parquet file
    the sha256 its commit recorded (truncation, bit flips), frame counts and frame indices of the
    annotations within the frames. CorruptFile (one line naming the file) otherwise."""
    path = Path(path)
    doc, info = _read_doc(path), _read_info(path)
    file = path / ANNOTATIONS
    if info["total_episodes"] != len(doc["episodes"]) or _stray_files(path, doc):
        raise CorruptFile(f"{path}: holds an unfinished episode (writer crashed?); "
                          "reopen it with EpisodeWriter(..., resume=True) to repair it")
    state, committed = _meta_state(path), doc["checkpoint"]
    for key, name in (("info", "info.json"), ("stats", "stats.json"), ("tasks", "tasks.parquet")):
        if state[key] != committed[key]:
            raise CorruptFile(f"{path / 'meta' / name}: differs from the metadata {ANNOTATIONS} committed")
    for name, digest in committed.get("sha256", {}).items():
        if not (path / name).is_file():
            raise CorruptFile(f"{path / name}: missing, but {ANNOTATIONS} commits an episode to it")
        if sha256_file(path / name) != digest:
            raise CorruptFile(f"{path / name}: not the file that was recorded (its sha256 differs from {ANNOTATIONS}'s)")
    counts: dict[int, int] = {}
    for data in sorted(path.glob("data/*/*.parquet")):
        try:
            if set(pq.read_schema(data).names) != set(info["features"]):
                raise CorruptFile(f"{data}: its columns are not the features meta/info.json lists")
            column = pq.read_table(data, columns=["episode_index"]).column(0).to_numpy()
        except CorruptFile:
            raise
        except Exception as e:  # pyarrow names its errors by what it met: ArrowInvalid, OSError, ...
            raise CorruptFile(f"{data}: unreadable parquet ({one_line(e)})") from None
        for index, count in zip(*np.unique(column, return_counts=True)):
            counts[int(index)] = counts.get(int(index), 0) + int(count)
    if sum(counts.values()) != info["total_frames"] or set(counts) - set(range(len(doc["episodes"]))):
        raise CorruptFile(f"{path / 'data'}: holds {sum(counts.values())} frames of episodes {sorted(counts)[:5]}..., "
                          f"but meta/info.json says {info['total_frames']} of {len(doc['episodes'])} episodes")
    for e in doc["episodes"]:
        n = e["num_frames"]
        if counts.get(e["episode_index"], 0) != n:
            raise CorruptFile(f"{file}: episode {e['episode_index']} annotates {n} frames, the data holds "
                              f"{counts.get(e['episode_index'], 0)}")
        for key in ("onset_frame", "oob_frame"):
            if e.get(key) is not None and not 0 <= e[key] < n:
                raise CorruptFile(f"{file}: episode {e['episode_index']}: {key} {e[key]} outside its {n} frames")
    return doc


def load_dataset(path: Path):
    """The folder as a LeRobotDataset, after check_dataset. A folder a crash left half-written is
    refused, as lerobot would try to download it from the Hub instead. Its tables are opened
    here, through a scratch cache (`_scratch_datasets_cache`) that keeps their files while the
    dataset lives."""
    doc = check_dataset(path)
    with _scratch_datasets_cache() as scratch:
        dataset = _lerobot()(doc["repo_id"], root=Path(path), video_backend="pyav")
        dataset.hf_dataset  # noqa: B018 - lerobot opens the data table on first use
        scratch.keep_until_freed(dataset)
    return dataset


def _parquet_files(root: Path) -> list[str]:
    """The parquet files lerobot writes an episode's rows into (data, episode metadata), relative."""
    return sorted(f.relative_to(root).as_posix() for pattern in ("data/*/*.parquet", "meta/episodes/*/*.parquet")
                  for f in root.glob(pattern))


def _stray_files(root: Path, doc: dict) -> list[Path]:
    """Parquet files holding none of the committed episodes: what a dead append left behind. The
    last commit lists its files; a folder committed before commits listed them is read instead."""
    listed = doc["checkpoint"].get("files") if isinstance(doc.get("checkpoint"), dict) else None
    if listed is not None:
        listed = set(listed)
        return [root / f for f in _parquet_files(root) if f not in listed]
    committed, data_path, keep, stray = len(doc["episodes"]), _meta_state(root)["info"]["data_path"], set(), []
    for f in sorted(root.glob("meta/episodes/*/*.parquet")):
        try:
            t = pq.read_table(f, columns=["episode_index", "data/chunk_index", "data/file_index"]).to_pydict()
        except Exception:  # a footer-less file of a dead writer, whatever pyarrow calls the error
            t = None
        if t and max(t["episode_index"]) < committed:
            keep |= {data_path.format(chunk_index=c, file_index=i) for c, i in zip(t["data/chunk_index"],
                                                                                   t["data/file_index"])}
        else:
            stray.append(f)
    return stray + [f for f in sorted(root.glob("data/*/*.parquet")) if f.relative_to(root).as_posix() not in keep]


def _parquet_stats(root: Path) -> dict[str, tuple[int, int]]:
    """(size, mtime) of every parquet file, relative path -> stat: what an episode's write changed."""
    return {f.relative_to(root).as_posix(): (f.stat().st_size, f.stat().st_mtime_ns) for f in root.rglob("*.parquet")}


def _meta_state(root: Path) -> dict:
    """lerobot's metadata files that every episode rewrites."""
    meta = root / "meta"
    try:
        return {"info": _read_info(root),
                "stats": json.loads((meta / "stats.json").read_text()) if (meta / "stats.json").exists() else None,
                "tasks": pd.read_parquet(meta / "tasks.parquet").sort_values("task_index").index.tolist()
                if (meta / "tasks.parquet").exists() else []}
    except CorruptFile:
        raise
    except Exception as exc:  # json's and pyarrow's errors on a damaged stats.json or tasks.parquet
        raise CorruptFile(f"{meta}: unreadable stats.json or tasks.parquet ({one_line(exc)})") from None


def _checkpoint(root: Path, previous: dict | None = None, changed: set[str] = frozenset()) -> dict:
    """The metadata as of a commit, and the parquet files holding its episodes (so that a resume
    finds a dead append's files without reading every episode's: flat cost per episode) with their
    sha256 (hashed again only where the episode's write changed them: `changed`). lerobot
    orders stats.json by iterating a set, which differs between processes, so it is rewritten
    here in feature order."""
    from lerobot.utils.io_utils import write_json
    state = _meta_state(root)
    if state["stats"] is not None:
        order = {key: i for i, key in enumerate(state["info"]["features"])}
        state["stats"] = {k: state["stats"][k]
                          for k in sorted(state["stats"], key=lambda k: (order.get(k, -1), k))}
        write_json(state["stats"], root / "meta" / "stats.json")
    files, known = _parquet_files(root), (previous or {}).get("sha256", {})
    return {**state, "files": files,
            "sha256": {f: known[f] if f in known and f not in changed else sha256_file(root / f) for f in files}}


def _rollback(root: Path, doc: dict) -> None:
    """Bring the folder back to its last commit; changes nothing in a cleanly written folder."""
    from lerobot.datasets.io_utils import write_tasks
    from lerobot.utils.io_utils import write_json
    ckpt, meta = doc.get("checkpoint"), root / "meta"
    if not isinstance(ckpt, dict) or {"info", "stats", "tasks"} - set(ckpt):
        raise CorruptFile(f"{root / ANNOTATIONS}: corrupt annotations file (no checkpoint to resume from)")
    for f in [*_stray_files(root, doc), root / (ANNOTATIONS + ".tmp")]:
        f.unlink(missing_ok=True)
    shutil.rmtree(root / "images", ignore_errors=True)
    if _meta_state(root) != {k: ckpt[k] for k in ("info", "stats", "tasks")}:
        write_json(ckpt["info"], meta / "info.json")
        (meta / "stats.json").unlink(missing_ok=True)
        (meta / "tasks.parquet").unlink(missing_ok=True)
        if ckpt["stats"] is not None:
            write_json(ckpt["stats"], meta / "stats.json")
        if ckpt["tasks"]:
            write_tasks(pd.DataFrame({"task_index": range(len(ckpt["tasks"]))},
                                     index=pd.Index(ckpt["tasks"], name="task")), root)
    if "files" in ckpt:
        missing = [f for f in ckpt["files"] if not (root / f).is_file()]
        if missing:
            raise CorruptFile(f"{root / missing[0]}: missing, but {ANNOTATIONS} commits an episode to it")
        return
    found = sum(pq.read_metadata(f).num_rows for f in root.glob("meta/episodes/*/*.parquet"))
    if found != len(doc["episodes"]):
        raise CorruptFile(f"{meta / 'episodes'}: holds {found} episodes but {ANNOTATIONS} "
                         f"annotates {len(doc['episodes'])}")


def _fsync(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def _np_scalar(o):
    """Numpy scalars (a seed, a frame index) are welcome in annotations."""
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"{type(o).__name__} {o!r} is not JSON-serialisable")


def _commit(root: Path, doc: dict) -> None:
    """Atomic: a reader (or a crash) sees the old annotations or the new ones, never half a file."""
    tmp = root / (ANNOTATIONS + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1, default=_np_scalar))
    _fsync(tmp)
    failpoint("episode-commit")
    os.replace(tmp, root / ANNOTATIONS)


def _latest_episode(root: Path):
    """What lerobot's writer needs of meta/episodes when it resumes: the last episode's row (where
    its data and metadata files and frame indices end). lerobot's own `load_episodes` converts every
    meta/episodes file through `datasets` on every resume, which made each episode of a 60-episode
    recording cost 1.7x the first's (`marmot bench record`); one parquet read keeps it flat."""
    import datasets.table

    last = sorted((Path(root) / "meta" / "episodes").glob("*/*.parquet"))[-1]
    table = pq.read_table(last)
    episodes = datasets.Dataset(datasets.table.InMemoryTable(table.slice(table.num_rows - 1)))
    return episodes.select_columns([key for key in episodes.features if not key.startswith("stats/")])


PNG_LEVEL = 1  # zlib level of the frames' PNGs: lerobot's 6 took 6.2 ms a Dave-2 frame, 1 takes 2.2 (19 % larger)


def _write_png_fast(write_image):
    """lerobot's write_image at PNG_LEVEL: it hard-codes level 6 for image features (1 for
    video frames), and encoding was most of an episode's write time. Still lossless."""
    return lambda image, fpath, _lerobots_level=None: write_image(image, fpath, compress_level=PNG_LEVEL)


def _embed_images_batched(dataset):
    """lerobot's embed_images (the PNG files' bytes into the table) a batch of rows at a time:
    its row-at-a-time map spent 2 ms a frame converting schemas; the table written is the same."""
    from datasets.table import embed_table_storage

    format = dataset.format
    return dataset.with_format("arrow").map(embed_table_storage, batched=True).with_format(**format)


@contextlib.contextmanager
def _lerobot_tamed(digest: str):
    """Works around five habits of `datasets` and lerobot in writing an episode. Each data
    parquet is stamped with a fingerprint hashed from the in-memory table, which holds the absolute
    paths of lerobot's temporary PNGs: the episode's content hash instead makes identical episodes
    byte-identical wherever the folder lives. Each resume converts all of meta/episodes into a
    fresh Arrow cache: only the last episode is read (`_latest_episode`), and what `datasets` still
    caches goes to a scratch folder (`_scratch_datasets_cache`). Frames are encoded at PNG_LEVEL and
    embedded in batches (`_write_png_fast`, `_embed_images_batched`): the two took 80 % of a write."""
    import datasets.arrow_dataset
    import lerobot.datasets.dataset_metadata as metadata
    import lerobot.datasets.dataset_writer as writer
    import lerobot.datasets.image_writer as image_writer

    write_image = image_writer.write_image
    saved = (datasets.arrow_dataset.generate_fingerprint, metadata.load_episodes, write_image, writer.embed_images)
    bars = not datasets.utils.are_progress_bars_disabled()  # add_episode hides the per-episode "Map" bar
    with _scratch_datasets_cache():
        datasets.arrow_dataset.generate_fingerprint = lambda dataset: digest
        metadata.load_episodes = _latest_episode
        image_writer.write_image = _write_png_fast(write_image)  # the writer threads look it up at each frame
        writer.embed_images = _embed_images_batched
        try:
            yield
        finally:
            (datasets.arrow_dataset.generate_fingerprint, metadata.load_episodes, image_writer.write_image,
             writer.embed_images) = saved
            if bars:
                datasets.utils.enable_progress_bars()


@contextlib.contextmanager
def _scratch_datasets_cache():
    """Points `datasets`' cache at a scratch folder inside it (the cache's disk: /tmp may be memory)
    while lerobot opens or writes a folder, and removes it once its last holder is done.
    `datasets` converts every parquet file it opens into an Arrow copy in its cache, under a new
    name for every folder and every change, and never removes one: in ~/.cache/huggingface/datasets
    they filled the disk (59 GB in a day of benchmarks and tests). The tables stay readable: they
    memory-map the removed files, which the system keeps until the tables are freed. A killed process
    cannot remove its folder: the next one to open a scratch folder there does."""
    import datasets.config

    with _scratch_state():
        if not _scratch["users"]:
            cache = Path(datasets.config.HF_DATASETS_CACHE)
            active = _scratch["active"]
            if active is None or not active.holders or active.path.parent != cache:
                _scratch["active"] = _ScratchFolder(cache)
            _scratch["saved"], datasets.config.HF_DATASETS_CACHE = datasets.config.HF_DATASETS_CACHE, _scratch["active"].path
        _scratch["users"] += 1
        folder = _scratch["active"]
        folder.holders += 1
    try:
        yield folder
    finally:
        with _scratch_state():
            _scratch["users"] -= 1
            if not _scratch["users"]:
                datasets.config.HF_DATASETS_CACHE = _scratch["saved"]
            folder.release()


class _ScratchFolder:
    """A scratch folder in a cache, held by this process, and what holds it: the open
    `_scratch_datasets_cache` blocks and the live datasets whose Arrow copies are in it."""

    def __init__(self, cache: Path):
        cache.mkdir(parents=True, exist_ok=True)
        _remove_unheld_scratch_folders(cache)
        self.path, self.held = _new_held_folder(cache)
        self.holders, self.tables = 0, collections.Counter()

    def release(self) -> None:
        """One holder less (in _scratch_state); the last one removes the folder."""
        self.holders -= 1
        if not self.holders:
            shutil.rmtree(self.path, ignore_errors=True)
            os.close(self.held)

    def keep_until_freed(self, dataset) -> None:
        """A dataset's Arrow copies stay as long as the dataset lives, so that it can be pickled, e.g.
        to a DataLoader's spawned workers, which reopen its tables by file name; they go when it is
        freed (or at exit). Copies that several live datasets share stay for the last of them."""
        tables = sorted({Path(f["filename"]).parent for table in (dataset.hf_dataset, dataset.meta.episodes)
                         if table is not None for f in table.cache_files})
        with _scratch_state():
            self.tables.update(tables)
            self.holders += 1
        weakref.finalize(dataset, self._freed, tables, os.getpid())

    def _freed(self, tables: list[Path], owner: int) -> None:
        """A finalizer, which may run inside _scratch_state (a garbage collection there): it leaves
        the work to whoever holds the state, or does it where nobody does."""
        if os.getpid() != owner:  # a forked child freeing its copy: the files are its parent's
            return
        _scratch["freed"].append((self, tables))
        if _scratch_lock.acquire(blocking=False):
            try:
                _free_tables()
            finally:
                _scratch_lock.release()


def _free_tables() -> None:
    """Removes the Arrow copies of the datasets freed, unless a live one shares them (in _scratch_state)."""
    while _scratch["freed"]:
        folder, tables = _scratch["freed"].pop()
        folder.tables.subtract(tables)
        for table in tables:
            if folder.tables[table] <= 0:
                del folder.tables[table]
                shutil.rmtree(table, ignore_errors=True)
        folder.release()


@contextlib.contextmanager
def _scratch_state():
    """The scratch folders' state, for this thread alone; datasets freed meanwhile are seen to on leaving."""
    with _scratch_lock:
        yield
        _free_tables()


_scratch_lock, _scratch = threading.Lock(), {"users": 0, "saved": None, "active": None, "freed": []}
SCRATCH_PREFIX, SCRATCH_HELD = "marmot-scratch-", "held"


def _new_held_folder(cache: Path) -> tuple[Path, int]:
    """A new scratch folder and the descriptor of its lock, an exclusive flock on its `held` file.
    The system releases it when the process ends, however it ends, wherever the process ran: a
    folder nobody holds is a killed process's. The folder gets its swept name only once held."""
    staging = Path(tempfile.mkdtemp(prefix=f".{SCRATCH_PREFIX}", dir=cache))
    held = os.open(staging / SCRATCH_HELD, os.O_CREAT | os.O_RDWR)
    with contextlib.suppress(OSError):  # a file system without locks: no folder there is ever swept
        fcntl.flock(held, fcntl.LOCK_EX)
    folder = cache / staging.name[1:]
    os.rename(staging, folder)
    return folder, held


def _remove_unheld_scratch_folders(cache: Path) -> None:
    """Removes the scratch folders whose process is gone (killed before its cleanup)."""
    for folder in cache.glob(f"{SCRATCH_PREFIX}*"):
        try:
            held = os.open(folder / SCRATCH_HELD, os.O_RDWR)
        except OSError:  # being removed by its process or another sweep, or not one of ours
            continue
        try:
            fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
            shutil.rmtree(folder, ignore_errors=True)
        except OSError:  # its process is alive (BlockingIOError), or the file system has no locks
            pass
        finally:
            os.close(held)


def _validate(frames: dict, fields: dict, features: dict) -> int:
    """Number of frames; ValueError naming the first field that is missing or mis-shaped."""
    if set(frames) != set(fields):
        raise ValueError(f"frames: expected keys {sorted(fields)}, got {sorted(frames)}")
    n = len(frames["image"]) if isinstance(frames["image"], np.ndarray) and frames["image"].ndim else 0
    for name, dtype in (*((camera, np.uint8) for camera in fields if camera.startswith("image")), ("state", np.float32),
                        ("action", np.float32), ("anomaly", np.bool_), ("oob", np.bool_)):
        shape = tuple(features[fields[name]]["shape"]) if dtype != np.bool_ else ()
        a = frames[name]
        if not isinstance(a, np.ndarray) or a.dtype != dtype or a.shape != (n, *shape) or n == 0:
            got = f"{a.dtype} {a.shape}" if isinstance(a, np.ndarray) else type(a).__name__
            raise ValueError(f"frames[{name!r}]: expected {np.dtype(dtype)} of shape {('T', *shape)} "
                             f"with T = len(frames['image']) = {n} >= 1, got {got}")
    return n


class EpisodeWriter:
    """Writes episodes of a case study to one dataset folder; context manager; safe to resume."""

    def __init__(self, root: Path, repo_id: str, case_study, state_names: list[str], *, resume: bool = False,
                 overwrite: bool = False, side_cameras: bool = False):
        """resume=True appends to the folder's dataset (creating it if missing); overwrite=True replaces it.
        The features (camera shape, actions) and fps are the case study's (a CaseStudy); side_cameras
        adds its left and right cameras (training data as Udacity records it)."""
        if resume and overwrite:
            raise ValueError("EpisodeWriter: resume and overwrite exclude each other")
        self.root, self.repo_id, self.state_names = Path(root), repo_id, list(state_names)
        self.case_study, self.features = case_study.name, case_study.features(self.state_names, side_cameras)
        self.fields = {**_FIELDS, **(SIDE_FIELDS if side_cameras else {})}
        self._closed = False
        if self.root.exists() and not _is_dataset(self.root) and any(self.root.iterdir()):
            raise FileExistsError(f"{self.root}: exists and is not a dataset; refusing to write into it")
        if _is_dataset(self.root) and resume:
            self._doc = _read_doc(self.root)
            recorded = (self._doc["repo_id"], self._doc.get("case_study", self.case_study), self._doc.get("state_names"))
            if recorded != (repo_id, self.case_study, self.state_names):
                raise ValueError(f"{self.root / ANNOTATIONS}: recorded as {recorded[0]!r} ({recorded[1]}) with state "
                                 f"{recorded[2]}, not {repo_id!r} ({self.case_study}) with {self.state_names}")
            _rollback(self.root, self._doc)
            return
        if _is_dataset(self.root) and not overwrite:
            raise FileExistsError(f"{self.root}: dataset exists; pass resume=True or overwrite=True")
        shutil.rmtree(self.root, ignore_errors=True)
        _lerobot().create(repo_id, fps=case_study.fps, features=self.features, root=self.root,
                          use_videos=False, video_backend="pyav").finalize()
        self._doc = {"repo_id": repo_id, "case_study": self.case_study, "state_names": self.state_names, "episodes": [],
                     "checkpoint": _checkpoint(self.root)}
        _commit(self.root, self._doc)

    @property
    def num_episodes(self) -> int:
        """Committed episodes, including those found in the folder on resume."""
        return len(self._doc["episodes"])

    def add_episode(self, frames: dict[str, np.ndarray], annotation: EpisodeAnnotation, task: str) -> int:
        """Write one episode, make it durable, then commit its annotation; returns its episode index."""
        if self._closed:
            raise RuntimeError(f"EpisodeWriter({self.root}) is closed")
        if annotation.case_study != self.case_study:
            raise ValueError(f"annotation: a {annotation.case_study} episode in a {self.case_study} dataset")
        n, entry = _validate(frames, self.fields, self.features), {**annotation.to_dict(), "episode_index": self.num_episodes}
        try:
            json.dumps(entry, default=_np_scalar)
        except (TypeError, ValueError) as e:
            raise ValueError(f"annotation: {e}") from None
        digest = hashlib.sha256(f"{self.num_episodes}\0{task}".encode())
        for name in self.fields:
            digest.update(np.ascontiguousarray(frames[name]).data)
        before = _parquet_stats(self.root)
        with _lerobot_tamed(digest.hexdigest()[:16]):
            ds = _lerobot().resume(self.repo_id, root=self.root, video_backend="pyav",
                                   image_writer_threads=_IMAGE_THREADS)
            try:
                for t in range(n):
                    ds.add_frame({**{key: frames[name][t] for name, key in self.fields.items()}, "task": task,
                                  "anomaly": frames["anomaly"][t:t + 1], "oob": frames["oob"][t:t + 1]})
                datasets.utils.disable_progress_bars()  # lerobot's resume switched them back on
                ds.save_episode()
                failpoint("episode-write")
                ds.finalize()
                after = _parquet_stats(self.root)
                changed = {f for f, stat in after.items() if before.get(f) != stat}
                for f in changed:  # a resumed lerobot writes new files only
                    _fsync(self.root / f)
            except BaseException:
                ds.finalize()
                _rollback(self.root, self._doc)
                raise
        doc = {**self._doc, "episodes": [*self._doc["episodes"], entry],
               "checkpoint": _checkpoint(self.root, self._doc["checkpoint"], changed)}
        _commit(self.root, doc)
        self._doc = doc
        return entry["episode_index"]

    def close(self) -> None:
        """Stops further writes; idempotent. Each episode was finalized when added, so nothing is pending."""
        self._closed = True

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
