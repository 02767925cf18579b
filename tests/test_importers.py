"""`marmot import`: fixtures in the MarMot Zenodo and ThirdEye/Udacity layouts -> LeRobot datasets."""

import csv

import cv2
import numpy as np
import pytest

from marmot_hub.datasets import read_episodes, read_frames
from test_cli import error_line, marmot, marmot_in_process


def _jpeg(path, value, size=(160, 120)):
    image = np.full((size[1], size[0], 3), value, np.uint8)
    image[:, : size[0] // 2, 2] = 200  # a red left half (BGR), to check the channel order
    cv2.imwrite(str(path), image)


def make_zenodo(root, n=6):
    """circuit-1/data_good.group1 (nominal) and circuit-1/data_a_fog3.x (filter anomaly with an OOB)."""
    for name, events in (("data_good.group1", []), ("data_a_fog3.group2", [("anomaly", 2), ("oob", 4), ("collision", 5)])):
        folder = root / "circuit-1" / name
        folder.mkdir(parents=True)
        numbers = [3, 10, 1, 7, 2, 5][:n]  # shuffled on purpose: order comes from the number after -img
        for k, number in enumerate(numbers):
            _jpeg(folder / f"120320231015-img{number}.jpg", 10 * number, size=(640, 480) if k == 0 else (160, 120))
        ordered = sorted(numbers)
        (folder / "labels.txt").write_text("".join(f"120320231015-img{m}.jpg:({0.1 * m:.2f}, {-0.2 * m:.2f})\n" for m in numbers))
        (folder / "events.csv").write_text("".join(f"{e},120320231015-img{ordered[i]}.jpg\n" for e, i in events))
    return root


def test_zenodo_fixture_imports_in_frame_order_with_labels_and_flags(tmp_path):
    src = make_zenodo(tmp_path / "zenodo")
    code, out, err = marmot("import", "marmot-zenodo", str(src), "--out", str(tmp_path / "out"))
    assert code == 0, err
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    nominal = tmp_path / "out" / "nominal-circuit-1"
    anomaly = tmp_path / "out" / "external_filter-circuit-1"
    assert LeRobotDataset("marmot/nominal-circuit-1", root=nominal).num_frames == 6
    frames = read_frames(anomaly)
    numbers = [1, 2, 3, 5, 7, 10]
    assert frames["state"][:, 0].tolist() == numbers
    assert np.allclose(frames["action"], [[0.1 * m, -0.2 * m] for m in numbers], atol=1e-6)
    assert frames["image"][:, 60, 10, 0].min() > 150  # red stays red (BGR -> RGB)
    assert frames["anomaly"].tolist() == [False, False, True, True, True, True]
    assert frames["oob"].tolist() == [False, False, False, False, True, True]
    (episode,) = read_episodes(anomaly)
    assert episode["group"] == "external_filter" and episode["anomaly"] == "fog"
    assert (episode["onset_frame"], episode["oob_frame"], episode["misbehaved"]) == (2, 4, True)


@pytest.mark.parametrize("breakage, needle", [
    (lambda f: (f / "labels.txt").write_text("garbage line\n"), "labels.txt:1: expected <image>:(<linear>, <angular>)"),
    (lambda f: (f / "labels.txt").write_text((f / "labels.txt").read_text().split("\n", 1)[1]), "no label for 1 frame(s)"),
    (lambda f: (f / "events.csv").write_text("oob,120320231015-img99.jpg\n"), "events.csv:1: unknown image"),
    (lambda f: (f / "120320231015-img7.jpg").write_bytes(b"not a jpeg"), "does not decode"),
    (lambda f: (f / "frame.jpg").write_bytes(b""), "frame name does not match"),
])
def test_bad_zenodo_fixtures_give_one_line_errors_and_no_output(tmp_path, capfd, breakage, needle):
    src = make_zenodo(tmp_path / "zenodo")
    breakage(src / "circuit-1" / "data_good.group1")
    code, _, err = marmot_in_process(capfd, "import", "marmot-zenodo", str(src), "--out", str(tmp_path / "out"))
    assert code == 2 and needle in error_line(err)
    assert not any(p.name.startswith("nominal") for p in (tmp_path / "out").iterdir())


def make_udacity(root, crashed=(0, 0, 1, 1, 1, 0, 0, 1)):
    (root / "IMG").mkdir(parents=True)
    with open(root / "driving_log.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frameId", "model", "anomaly_detector", "threshold", "sim_name", "lap", "waypoint", "loss", "cte",
                    "steering_angle", "throttle", "brake", "speed", "crashed", "center", "tot_OBEs", "tot_crashes"])
        for i, c in enumerate(crashed):
            name = f"center_{i:03d}.jpg"
            _jpeg(root / "IMG" / name, 20 * i, size=(320, 160))
            w.writerow([i, "dave2", "VAE", 0.1, "gauss-journal-track1-rain", 1 + i // 4, i, 0.01 * i, 0.5 * i,
                        -0.1 * i, 0.2, 0, 20.0, c, f"C:\\Users\\sim\\IMG\\{name}", 0, 0])
    return root


def test_udacity_fixture_imports_laps_with_oob_and_recovery_frames(tmp_path):
    src = make_udacity(tmp_path / "thirdeye")
    code, _, err = marmot("import", "udacity-ase22", str(src), "--out", str(tmp_path / "out"))
    assert code == 0, err
    root = tmp_path / "out" / "udacity-thirdeye"
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    assert LeRobotDataset("marmot/udacity-thirdeye", root=root).num_frames == 8
    frames = read_frames(root)
    assert frames["oob"].tolist() == [False, False, True, True, True, False, False, True]
    assert np.allclose(frames["action"][:, 0], [-0.1 * i for i in range(8)], atol=1e-6)  # Dave-2's steering
    original = cv2.cvtColor(cv2.imread(str(src / "IMG" / "center_005.jpg")), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(frames["image"][5], original)  # ThirdEye's 160x320 frame as it is
    first, second = read_episodes(root)
    assert (first["num_frames"], second["num_frames"]) == (4, 4)
    assert (first["oob_frames"], first["recovery_frames"], first["oob_frame"]) == ([2], [], 2)
    assert (second["oob_frames"], second["recovery_frames"], second["oob_frame"]) == ([0, 3], [1], 0)
    assert first["group"] == "external_environmental" and first["anomaly"] == "rain" and first["circuit"] == "gauss-journal-track1-rain"


def test_a_whole_thirdeye_download_imports_each_recording_by_its_name(tmp_path):
    """Every folder holding a driving_log.csv is a recording; ThirdEye's folder names say the group."""
    root = tmp_path / "download"
    make_udacity(root / "xai-track1-fog-40")
    make_udacity(root / "mutants" / "udacity_change_label_mutated0_MP_12.5_4")
    make_udacity(root / "track1-nominal-retrain")
    code, out, err = marmot("import", "udacity-ase22", str(root), "--out", str(tmp_path / "out"))
    assert code == 0, err
    kinds = {}
    for name in ("udacity-xai-track1-fog-40", "udacity-mutants-udacity_change_label_mutated0_MP_12.5_4", "udacity-track1-nominal-retrain"):
        first = read_episodes(tmp_path / "out" / name)[0]
        kinds[name] = (first["group"], first["anomaly"], first["severity"], first["driver"])
    assert kinds == {
        "udacity-xai-track1-fog-40": ("external_environmental", "fog", "40", "dave2"),
        "udacity-mutants-udacity_change_label_mutated0_MP_12.5_4": ("internal", "change_label", "12.5_4",
                                                                    "udacity_change_label_mutated0_MP_12.5_4"),
        "udacity-track1-nominal-retrain": ("nominal", None, None, "dave2"),
    }
    make_udacity(tmp_path / "other" / "run-7")
    log = tmp_path / "other" / "run-7" / "driving_log.csv"
    log.write_text(log.read_text().replace("gauss-journal-track1-rain", "run-7"))
    code, _, err = marmot("import", "udacity-ase22", str(tmp_path / "other"), "--out", str(tmp_path / "out2"))
    assert code == 2 and "neither the folder name nor sim_name 'run-7'" in error_line(err)
    assert not any((tmp_path / "out2").iterdir())


def test_udacity_into_the_leorover_case_study(tmp_path):
    """--case-study leorover: frames resized to 120x160, (throttle, steering) in (linear, angular)."""
    src = make_udacity(tmp_path / "thirdeye")
    code, _, err = marmot("import", "udacity-ase22", str(src), "--out", str(tmp_path / "out"), "--case-study", "leorover")
    assert code == 0, err
    frames = read_frames(tmp_path / "out" / "udacity-thirdeye")
    assert frames["image"].shape[1:] == (120, 160, 3)
    assert np.allclose(frames["action"], [[0.2, -0.1 * i] for i in range(8)], atol=1e-6)


def test_bad_udacity_fixtures(tmp_path):
    src = make_udacity(tmp_path / "thirdeye")
    (src / "IMG" / "center_003.jpg").unlink()
    code, _, err = marmot("import", "udacity-ase22", str(src), "--out", str(tmp_path / "out"))
    assert code == 2 and "driving_log.csv:5: image" in error_line(err)
    log = src / "driving_log.csv"
    log.write_text(log.read_text().replace("gauss-journal-track1-rain,1,", "gauss-journal-track1-rain,one,", 1))
    code, _, err = marmot("import", "udacity-ase22", str(src), "--out", str(tmp_path / "out2"))
    assert code == 2 and "driving_log.csv:2: unparseable row" in error_line(err)
