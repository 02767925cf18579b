"""Tests for marmot_hub.sim.corruptions (Hendrycks & Dietterich external filter anomalies)."""
import cv2
import numpy as np
import pytest

from marmot_hub.sim.corruptions import CORRUPTIONS, PAPER_LEVELS, corrupt, max_severity, parameters

RANDOM = ("gaussian_noise", "shot_noise", "impulse_noise", "speckle_noise", "fog", "spatter")
# Only their weakest and strongest levels are compared: nearest-neighbour pixelation is not
# monotone in pixel difference, and fog's random height map outweighs the step between levels
# (levels 3 and 4 even share the same strength and differ only in roughness).
NOT_MONOTONE = ("pixelate", "fog")


@pytest.fixture(scope="module")
def image():
    """Colourful, textured mid-range frame: smoothed noise plus 8-pixel checkerboard."""
    rng = np.random.default_rng(123)
    base = cv2.GaussianBlur(rng.integers(40, 200, (120, 160, 3), dtype=np.uint8), (5, 5), 0)
    yy, xx = np.mgrid[:120, :160]
    checker = (((yy // 8 + xx // 8) % 2) * 40 - 20)[..., None]
    return np.clip(base.astype(int) + checker, 0, 255).astype(np.uint8)


def mad(a, b):
    return float(np.abs(a.astype(np.float64) - b).mean())


def test_names_and_levels():
    assert CORRUPTIONS == (
        "gaussian_noise", "shot_noise", "impulse_noise", "defocus_blur", "fog", "brightness",
        "contrast", "pixelate", "jpeg", "speckle_noise", "gaussian_blur", "spatter", "saturate")
    # The paper's severities run 0..5 (SPEC section 11); past them each kind extends to its cap.
    assert PAPER_LEVELS == 5 and all(max_severity(kind) >= 6 for kind in CORRUPTIONS)


@pytest.mark.parametrize("kind", CORRUPTIONS)
def test_output_and_monotone_severity(kind, image):
    before = image.copy()
    diffs = []
    for severity in range(PAPER_LEVELS + 1):
        level = []
        for seed in range(4):  # the same seeds at every level
            out = corrupt(image, kind, severity, np.random.default_rng(seed))
            assert out.dtype == np.uint8 and out.shape == image.shape
            assert not np.shares_memory(out, image)
            level.append(mad(out, image))
        diffs.append(np.mean(level))
    np.testing.assert_array_equal(image, before)  # input untouched
    assert min(diffs) > 0, diffs
    assert diffs[-1] > diffs[0], diffs
    if kind not in NOT_MONOTONE:
        assert all(b >= a - 0.5 for a, b in zip(diffs, diffs[1:])), diffs


@pytest.mark.parametrize("kind", CORRUPTIONS)
def test_seeded(kind, image):
    a = corrupt(image, kind, 3, np.random.default_rng(7))
    b = corrupt(image, kind, 3, np.random.default_rng(7))
    c = corrupt(image, kind, 3, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert (kind in RANDOM) == (not np.array_equal(a, c))


def test_works_on_other_sizes():
    img = np.random.default_rng(0).integers(0, 256, (37, 53, 3), dtype=np.uint8)
    for kind in CORRUPTIONS:
        assert corrupt(img, kind, 5, np.random.default_rng(0)).shape == img.shape


def test_brightness_raises_value(image):
    value = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)[..., 2].mean()
    out = corrupt(image, "brightness", 2, np.random.default_rng(0))
    assert cv2.cvtColor(out, cv2.COLOR_RGB2HSV)[..., 2].mean() > value + 40


def test_contrast_lowers_std(image):
    assert corrupt(image, "contrast", 3, np.random.default_rng(0)).std() < 0.5 * image.std()


def test_gaussian_blur_lowers_high_frequencies(image):
    def energy(img):
        return cv2.Laplacian(img.astype(np.float32), cv2.CV_32F).var()

    blurred = [energy(corrupt(image, "gaussian_blur", s, np.random.default_rng(0))) for s in (0, 5)]
    assert blurred[1] < blurred[0] < 0.5 * energy(image)


def test_jpeg_levels_differ(image):
    best, worst = (corrupt(image, "jpeg", s, np.random.default_rng(0)) for s in (0, 5))
    assert mad(worst, best) > 1


def test_shot_noise_is_poisson():
    """Mean stays, variance is x / c (in units of full scale) for the exact Poisson sampler."""
    flat = np.full((200, 200, 3), 128, np.uint8)
    out = corrupt(flat, "shot_noise", 2, np.random.default_rng(0)) / 255  # c = 25
    assert abs(out.mean() - 128 / 255) < 0.005
    assert out.var() == pytest.approx(128 / 255 / 25, rel=0.05)


@pytest.mark.parametrize(("args", "bad"), [
    (("fog2", 0), "fog2"),
    (("fog", 10.5), "10.5"),
    (("contrast", 6.5), "6.5"),
    (("fog", -1), "-1"),
    (("fog", "2"), "'2'"),
])
def test_bad_kind_or_severity(image, args, bad):
    with pytest.raises(ValueError, match="valid") as err:
        corrupt(image, *args, np.random.default_rng(0))
    assert bad in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("bad", [
    np.zeros((120, 160), np.uint8),
    np.zeros((120, 160, 4), np.uint8),
    np.zeros((120, 160, 3), np.float32),
])
def test_bad_image(bad):
    with pytest.raises(ValueError, match="uint8") as err:
        corrupt(bad, "fog", 0, np.random.default_rng(0))
    assert str(bad.shape) in str(err.value) or str(bad.dtype) in str(err.value)


def test_continuous_severity_interpolates_and_extends_to_the_cap():
    assert parameters("gaussian_noise", 3) == 0.18 and parameters("fog", 4) == (2.5, 1.5)  # the reference's levels
    assert parameters("gaussian_noise", 2.5) == pytest.approx(0.15)  # halfway between 0.12 and 0.18
    assert parameters("gaussian_noise", 7) == pytest.approx(0.62)  # level 5's step (+0.12) goes on
    assert parameters("contrast", max_severity("contrast")) == pytest.approx(0.0)  # a flat image: contrast's cap
    assert parameters("jpeg", max_severity("jpeg")) == 1 and isinstance(parameters("jpeg", 5.5), int)
    assert isinstance(parameters("defocus_blur", 7.3)[0], int)  # a disk radius stays whole
    assert parameters("spatter", 3.4)[5] == 0 and parameters("spatter", 3.6)[5] == 1  # mud: the nearest level's


@pytest.mark.parametrize("kind", [k for k in CORRUPTIONS if k not in NOT_MONOTONE])
def test_past_level_five_changes_the_image_more(kind, image):
    diffs = [np.mean([mad(corrupt(image, kind, s, np.random.default_rng(seed)), image) for seed in range(3)])
             for s in (2.5, max_severity(kind))]
    assert diffs[1] > diffs[0], diffs
