"""Property-based: readers and importers given mutated versions of valid inputs end with a clean
error (MarmotError, one line) or a correct result, never a traceback."""

import json
import shutil
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from marmot_hub.datasets import ANNOTATIONS, check_dataset, read_frames
from marmot_hub.errors import CorruptFile, MarmotError
from marmot_hub.importers import IMPORTERS
from marmot_hub.models import LeoRoverConfig, LeoRoverNet, load_model
from marmot_hub.record import load_preset
from marmot_hub.case_studies import get_case_study
from test_importers import make_udacity
from test_recording import write

BOUNDED = settings(max_examples=25, deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate],
                   suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
JSON = st.recursive(st.none() | st.booleans() | st.integers(-2**40, 2**40) | st.floats(allow_nan=True) | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
                    max_leaves=6)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset") / "ds"
    write(root, [1, 2])
    return root, read_frames(root)


def clean_or_correct(root, frames):
    """check_dataset refuses the folder with a CorruptFile/MarmotError, or it reads back the frames."""
    try:
        check_dataset(root)
    except MarmotError as exc:
        assert "\n" not in str(exc) and str(root) in str(exc)
        return False
    got = read_frames(root)
    for key, want in frames.items():
        np.testing.assert_array_equal(got[key], want)
    return True


def mutate_json(obj, path, pick, value, delete):
    """obj with one item (found along path, as far as it exists, then the pick-th) replaced or deleted."""
    node = obj
    for key in path:
        child = node.get(key) if isinstance(node, dict) else node[key % len(node)] if node and isinstance(key, int) else None
        if not isinstance(child, (dict, list)) or not child:
            break
        node = child
    if isinstance(node, dict) and node:
        key = sorted(node)[pick % len(node)]
        node.pop(key) if delete else node.__setitem__(key, value)
    elif isinstance(node, list) and node:
        node.pop(pick % len(node)) if delete else node.__setitem__(pick % len(node), value)
    return obj


@pytest.mark.parametrize("file", [ANNOTATIONS, "meta/info.json"])
@BOUNDED
@given(path=st.lists(st.sampled_from(["episodes", "checkpoint", "features", "info", "sha256", 0, 1]), min_size=1, max_size=4),
       pick=st.integers(0, 40), value=JSON, delete=st.booleans())
def test_mutated_metadata_is_refused_or_read_correctly(dataset, file, path, pick, value, delete):
    root, frames = dataset
    target = root / file
    original = target.read_text()
    try:
        target.write_text(json.dumps(mutate_json(json.loads(original), path, pick, value, delete)))
        clean_or_correct(root, frames)
    finally:
        target.write_text(original)


@BOUNDED
@given(where=st.floats(0, 1, exclude_max=True), truncate=st.booleans(), bit=st.integers(0, 7))
def test_changed_data_bytes_are_always_refused(dataset, where, truncate, bit):
    root, frames = dataset
    target = sorted(root.glob("data/*/*.parquet"))[0]
    original = target.read_bytes()
    at = int(where * len(original))
    try:
        target.write_bytes(original[:at] if truncate else original[:at] + bytes([original[at] ^ (1 << bit)]) + original[at + 1:])
        with pytest.raises(CorruptFile, match="not the file that was recorded"):
            check_dataset(root)
    finally:
        target.write_bytes(original)


@pytest.fixture(scope="module")
def model_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("model") / "m"
    LeoRoverNet(LeoRoverConfig()).save_pretrained(folder)
    return folder


@BOUNDED
@given(where=st.floats(0, 1, exclude_max=True), value=st.integers(0, 255), truncate=st.booleans())
def test_a_changed_safetensors_header_is_refused_or_loads_the_same_weights(model_folder, tmp_path, where, value, truncate):
    weights = model_folder / "model.safetensors"
    data = weights.read_bytes()
    (n,) = struct.unpack("<Q", data[:8])
    at = int(where * (8 + n))
    folder = tmp_path / "m"
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(model_folder, folder)
    (folder / "model.safetensors").write_bytes(data[:at] if truncate else data[:at] + bytes([value]) + data[at + 1:])
    try:
        model = load_model(folder)
    except MarmotError as exc:
        assert "\n" not in str(exc)
        return
    want = load_model(model_folder).state_dict()
    assert all(np.array_equal(t.numpy(), want[k].numpy()) for k, t in model.state_dict().items())


@BOUNDED
@given(path=st.lists(st.sampled_from(["architecture", "conv_channels", "dropout", "image_shape", 0]), min_size=1, max_size=2),
       pick=st.integers(0, 40), value=JSON, delete=st.booleans())
def test_a_mutated_model_config_is_refused_or_loads(model_folder, tmp_path, path, pick, value, delete):
    folder = tmp_path / "m"
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(model_folder, folder)
    config = folder / "config.json"
    config.write_text(json.dumps(mutate_json(json.loads(config.read_text()), path, pick, value, delete)))
    try:
        load_model(folder)
    except MarmotError as exc:
        assert "\n" not in str(exc)


@BOUNDED
@given(section=st.sampled_from(["training", "evaluation", "calibration"]), key=st.sampled_from(["laps", "circuits", "seed", "lapz", "steps"]),
       value=JSON)
def test_a_mutated_preset_is_refused_or_loads(tmp_path, section, key, value):
    preset = tmp_path / "p.yaml"
    preset.write_text(json.dumps({section: {key: value}}))  # JSON is YAML
    try:
        load_preset(str(preset), get_case_study("leorover"))
    except MarmotError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=12, deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate], suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(row=st.integers(1, 8), column=st.integers(0, 16), text=st.text(st.characters(codec="utf-8", exclude_characters="\r\n\0"), max_size=12))
def test_a_mutated_thirdeye_log_imports_or_is_refused_without_output(tmp_path_factory, row, column, text):
    import csv

    src = make_udacity(tmp_path_factory.mktemp("thirdeye") / "src")
    log = src / "driving_log.csv"
    rows = list(csv.reader(log.open(newline="")))
    rows[row][column] = text
    with log.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    out = src.parent / "out"
    try:
        for root in IMPORTERS["udacity-ase22"](src, out, get_case_study("dave2")):
            check_dataset(root)
    except MarmotError as exc:
        assert "\n" not in str(exc)
        assert not any(p.is_dir() and not p.name.startswith(".") for p in out.glob("*")), list(out.iterdir())
