"""Corrupt inputs are refused cleanly: exit 2, one line naming the file and what is wrong, nothing
written, the run left as it was. Each case corrupts one file of a linked copy of the smoke run and
runs the command that reads it, and `marmot verify`."""

import json
import os
import shutil
import struct

import pytest
import torch
from safetensors.torch import load_file, save_file

from marmot_hub.cli import main

pytestmark = pytest.mark.slow

DATASET = "nominal-circuit-1"
MODEL = "leorover-dnn"


def replace(file, data: bytes):
    """New bytes under the file's name (the linked copy's other names keep the smoke run's)."""
    tmp = file.with_name(file.name + ".corrupting")
    tmp.write_bytes(data)
    os.replace(tmp, file)


def edit_json(file, change):
    obj = json.loads(file.read_text())
    change(obj)
    replace(file, json.dumps(obj).encode())


def flip_bit(file, offset: int):
    data = bytearray(file.read_bytes())
    data[offset] ^= 0x10
    replace(file, bytes(data))


def data_file(run):
    return run / "datasets" / DATASET / "data" / "chunk-000" / "file-000.parquet"


def annotations(run):
    return run / "datasets" / DATASET / "meta" / "marmot_episodes.json"


def weights(run):
    return run / "models" / MODEL / "model.safetensors"


def change_tensor(run, change):
    tensors = load_file(str(weights(run)))
    name = sorted(tensors)[0]
    tensors[name] = change(tensors[name])
    tmp = weights(run).with_name("new.safetensors")
    save_file(tensors, str(tmp))
    replace(weights(run), tmp.read_bytes())
    tmp.unlink()


def overlong_header(run):
    """A header whose last tensor ends past the end of the file."""
    data = weights(run).read_bytes()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n])
    last = max((k for k in header if k != "__metadata__"), key=lambda k: header[k]["data_offsets"][1])
    header[last]["data_offsets"][1] += 4096
    header[last]["shape"] = [header[last]["data_offsets"][1] // 4 - header[last]["data_offsets"][0] // 4]
    text = json.dumps(header).encode()
    replace(weights(run), struct.pack("<Q", len(text)) + text + data[8 + n:])


def flip_inside_png(run):
    file = data_file(run)
    flip_bit(file, file.read_bytes().index(b"\x89PNG") + 300)


SCORE = ["score", "--out", "{run}", "--threads", "1"]
CASES = {  # name: (corrupt(run) -> None, command, what the one line says)
    "data parquet truncated": (lambda r: replace(data_file(r), data_file(r).read_bytes()[:5000]), SCORE, "file-000.parquet: not the file that was recorded"),
    "data parquet bit flip": (lambda r: flip_bit(data_file(r), data_file(r).stat().st_size // 2), SCORE, "file-000.parquet: not the file that was recorded"),
    "image bit flip": (flip_inside_png, SCORE, "file-000.parquet: not the file that was recorded"),
    "info.json wrong type": (lambda r: edit_json(r / "datasets" / DATASET / "meta" / "info.json", lambda o: o.update(total_frames="many")),
                             SCORE, "info.json: 'total_frames' must be int, got many"),
    "info.json missing key": (lambda r: edit_json(r / "datasets" / DATASET / "meta" / "info.json", lambda o: o.pop("features")),
                              SCORE, "info.json: 'features' must be dict, got nothing"),
    "info.json not json": (lambda r: replace(r / "datasets" / DATASET / "meta" / "info.json", b"{\"fps\": 1"), SCORE, "info.json: corrupt metadata"),
    "annotations wrong type": (lambda r: edit_json(annotations(r), lambda o: o["episodes"][0].update(num_frames="ten")),
                               SCORE, "marmot_episodes.json: episode 0: 'num_frames' must be int, got ten"),
    "annotations missing key": (lambda r: edit_json(annotations(r), lambda o: o["episodes"][0].pop("group")),
                                SCORE, "marmot_episodes.json: episode 0: 'group' must be str, got nothing"),
    "annotations frame count": (lambda r: edit_json(annotations(r), lambda o: o["episodes"][0].update(num_frames=o["episodes"][0]["num_frames"] + 1)),
                                SCORE, "marmot_episodes.json: episode 0 annotates"),
    "oob frame past the end": (lambda r: edit_json(annotations(r), lambda o: o["episodes"][0].update(oob_frame=o["episodes"][0]["num_frames"] + 5)),
                               SCORE, "marmot_episodes.json: episode 0: oob_frame"),
    "safetensors truncated": (lambda r: replace(weights(r), weights(r).read_bytes()[:-100]), SCORE, "model.safetensors: not loadable safetensors"),
    "safetensors wrong shape": (lambda r: change_tensor(r, lambda t: t.reshape(-1)[:-1].clone()), SCORE, "model.safetensors: not loadable safetensors"),
    "safetensors wrong dtype": (lambda r: change_tensor(r, lambda t: t.to(torch.float64)), SCORE, "is torch.float64"),
    "safetensors header past the end": (overlong_header, SCORE, "model.safetensors: not loadable safetensors"),
    "unknown architecture": (lambda r: edit_json(r / "models" / MODEL / "config.json", lambda o: o.update(architecture="resnet")),
                             SCORE, "config.json: unknown architecture 'resnet'"),
    "index names a missing model": (lambda r: edit_json(r / "models" / "index.json", lambda o: o.append({"name": "ghost", "role": "mutant"})),
                                    SCORE, "index.json: names model 'ghost'"),
    "preset unknown key": (lambda r: (r / "bad.yaml").write_text("training:\n  lapz: 2\n"), ["record", "--preset", "{run}/bad.yaml", "--out", "{run}/new"],
                           "bad.yaml: invalid preset"),
    "preset wrong type": (lambda r: (r / "bad.yaml").write_text("training:\n  laps: many\n"), ["record", "--preset", "{run}/bad.yaml", "--out", "{run}/new"],
                          "bad.yaml: invalid preset"),
}


def listing(root):
    return {p.relative_to(root).as_posix(): (p.stat().st_size, p.stat().st_mtime_ns) if p.is_file() else None for p in root.rglob("*")}


@pytest.mark.parametrize("case", list(CASES))
def test_a_corrupt_input_exits_2_with_one_line_and_writes_nothing(smoke, tmp_path, capsys, case):
    corrupt, command, needle = CASES[case]
    run = tmp_path / "run"
    shutil.copytree(smoke[0], run, copy_function=os.link)
    corrupt(run)
    before = listing(run)
    capsys.readouterr()
    for args in (command, ["verify", "{run}"]) if command is SCORE else (command,):
        assert main([a.format(run=run) for a in args]) == 2
        lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
        assert len(lines) == 1 and needle in lines[0], lines
        assert listing(run) == before
