"""Hendrycks & Dietterich (ICLR 2019) image corruptions, as the MarMot LeoRover case applied them.

Parameter lists come from the MarMot reference, ``jonayerdi/marmot``
``leorover_scripts/hendrycks.py`` (the revision that sits beside
``HendrycksAnomalies{Misbehave,NoMisbehave}.csv``), which took them from ImageNet-C
(``hendrycks/robustness`` ``make_imagenet_c.py``).  Severity indexes each list from 0 and every
corruption has six levels, so the severities of the paper's CSV files (0..5) pick exactly the
parameters the rover used:

* gaussian_noise, shot_noise, speckle_noise, contrast: the reference indexes six-entry lists
  from 0 (it put a milder level 0 in front of ImageNet-C's five); taken as they are.
* the other nine: the reference indexes ImageNet-C's five entries with ``severity - 1``, so
  level s here is its severity s.  Level 0 is added here (marked ``added``): the paper never
  uses it, and the reference would have wrapped round to its strongest entry.  It is about
  0.6x as strong as level 1 (the ratio of the reference's own added levels), or ImageNet-C's
  original first level where the reference changed it (spatter).

numpy + OpenCV only: skimage's gaussian filter becomes ``cv2.GaussianBlur`` (truncate 4,
replicated border), its salt-and-pepper noise a per-value uniform draw; all randomness comes
from the caller's ``numpy.random.Generator``.  Results are truncated to uint8 like the
reference's ``astype(np.uint8)``.  The rover corrupted OpenCV BGR frames while ours are RGB, so
JPEG encodes in BGR and spatter's colours are the ones the rover's frames really got.
"""
from functools import lru_cache

import cv2
import numpy as np

_SPATTER_EMBOSS = np.array([[-2, -1, 0], [-1, 1, 1], [0, 1, 2]], np.float32)
# The reference's turquoise (175, 238, 238) and brown (63, 42, 20) were written in BGR channel
# order, so the rover's frames got pale yellow water and dark blue mud; these are those, in RGB.
_WATER = np.array([238, 238, 175], np.float32) / 255
_MUD = np.array([20, 42, 63], np.float32) / 255
_GUIDE_BINS = 4096


def _unit(img):
    return img.astype(np.float32) / 255


def _gauss(x, sigma):
    """skimage.filters.gaussian (truncate=4, mode='nearest') in OpenCV."""
    k = 2 * int(4 * sigma + 0.5) + 1
    return cv2.GaussianBlur(x, (k, k), sigma, borderType=cv2.BORDER_REPLICATE)


def _gaussian_noise(img, c, rng):
    x = _unit(img)
    return (x + c * rng.standard_normal(x.shape, dtype=np.float32)) * 255


@lru_cache(maxsize=None)
def _poisson_tables(c):
    """CDF of Poisson(v * c / 255) per uint8 value v (tail cut off < 1e-15), and a guide table."""
    top = int(c + 10 * c**0.5 + 10)
    lam = np.arange(256)[:, None] * (c / 255)
    pmf = np.exp(-lam) * np.cumprod(np.hstack([np.ones((256, 1)), lam / np.arange(1, top)]), axis=1)
    cdf = np.cumsum(pmf, axis=1)
    cdf[:, -1] = 1.0
    bins = np.arange(_GUIDE_BINS) / _GUIDE_BINS
    return cdf, np.stack([np.searchsorted(row, bins) for row in cdf]).astype(np.int16)


def _shot_noise(img, c, rng):
    """Poisson(x * c) / c, drawn exactly by inverse CDF with a guide table: 3x numpy's poisson."""
    cdf, guide = _poisson_tables(c)
    v, u = img.ravel(), rng.random(img.size)
    k = guide[v, (u * _GUIDE_BINS).astype(np.intp)]
    todo = np.flatnonzero(u > cdf[v, k])
    while todo.size:
        k[todo] += 1
        todo = todo[u[todo] > cdf[v[todo], k[todo]]]
    return k.reshape(img.shape) * (255 / c)


def _impulse_noise(img, c, rng):
    """skimage random_noise(mode='s&p', amount=c): each value flips with chance c, half to 0."""
    u = rng.random(img.shape, dtype=np.float32)
    out = img.copy()
    out[u < c] = 255
    out[u < c / 2] = 0
    return out


def _speckle_noise(img, c, rng):
    x = _unit(img)
    return x * (1 + c * rng.standard_normal(x.shape, dtype=np.float32)) * 255


def _contrast(img, c, rng):
    x = _unit(img)
    mean = x.mean(axis=(0, 1))
    return ((x - mean) * c + mean) * 255


@lru_cache(maxsize=None)
def _disk(radius, alias_blur):
    """Normalised disk on a grid of at least 17x17, anti-aliased as the reference does."""
    r = max(radius, 8)
    axis = np.arange(-r, r + 1)
    disk = (axis[:, None] ** 2 + axis[None, :] ** 2 <= radius**2).astype(np.float32)
    k = 3 if radius <= 8 else 5
    return cv2.GaussianBlur(disk / disk.sum(), (k, k), alias_blur)


def _defocus_blur(img, c, rng):
    """uint8 in, float out: exact, and 10x faster than float input (OpenCV sends that via a DFT)."""
    return cv2.filter2D(img, cv2.CV_32F, _disk(*c))


def _gaussian_blur(img, c, rng):
    return _gauss(_unit(img), c) * 255


def _plasma(size, decay, rng):
    """Diamond-square height map in [0, 1] on a size x size torus (size a power of two)."""
    m = np.zeros((size, size))
    step, wibble = size, 100.0

    def jitter(total):  # mean of the four neighbours plus noise of amplitude wibble**2
        return total / 4 + wibble * rng.uniform(-wibble, wibble, total.shape)

    while step >= 2:
        h = step // 2
        corners = m[::step, ::step]
        right = np.roll(corners, -1, 1)
        m[h::step, h::step] = jitter(corners + right + np.roll(corners + right, -1, 0))
        centres = m[h::step, h::step]
        m[::step, h::step] = jitter(centres + np.roll(centres, 1, 0) + corners + right)
        m[h::step, ::step] = jitter(
            centres + np.roll(centres, 1, 1) + corners + np.roll(corners, -1, 0))
        step, wibble = h, wibble / decay
    m -= m.min()
    return m / m.max()


def _fog(img, c, rng):
    """The map is the reference's: the next power of two covering the image, cropped."""
    x = _unit(img)
    height, width = x.shape[:2]
    size = max(2, 1 << (max(height, width) - 1).bit_length())
    peak = x.max()
    x += c[0] * _plasma(size, c[1], rng)[:height, :width, None].astype(np.float32)
    return x * (peak / (peak + c[0])) * 255


def _hsv_affine(img, channel, scale, offset, top):
    """Scale and shift one OpenCV float HSV channel (V is 0..255 here, S 0..1), capped at top."""
    hsv = cv2.cvtColor(img.astype(np.float32), cv2.COLOR_RGB2HSV)
    hsv[..., channel] = np.minimum(hsv[..., channel] * scale + offset, top)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def _brightness(img, c, rng):
    return _hsv_affine(img, 2, 1.0, c, 255.0)


def _saturate(img, c, rng):
    return _hsv_affine(img, 1, c[0], c[1], 1.0)


def _pixelate(img, c, rng):
    """Nearest-neighbour both ways, as the LeoRover reference (ImageNet-C uses a box filter)."""
    height, width = img.shape[:2]
    small = cv2.resize(img, (max(1, int(width * c)), max(1, int(height * c))),
                       interpolation=cv2.INTER_NEAREST)
    return cv2.resize(small, (width, height), interpolation=cv2.INTER_NEAREST)


def _jpeg(img, c, rng):
    bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    _, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, c])
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _spatter(img, c, rng):
    """Water drops (embossed edges of a thresholded noise field) or, with mud set, opaque mud."""
    loc, scale, sigma, cut, mix, mud = c
    x = _unit(img)
    liquid = _gauss(rng.normal(loc, scale, x.shape[:2]).astype(np.float32), sigma)
    if mud:
        m = _gauss((liquid > cut).astype(np.float32), mix)
        m = np.where(m < 0.8, 0, m)[..., None]
        return (x * (1 - m) + _MUD * m) * 255
    liquid = (np.where(liquid < cut, 0, np.minimum(liquid, 1)) * 255).astype(np.uint8)
    dist = cv2.distanceTransform(255 - cv2.Canny(liquid, 50, 150), cv2.DIST_L2, 5)
    dist = cv2.equalizeHist(cv2.blur(np.minimum(dist, 20), (3, 3)).astype(np.uint8))
    dist = cv2.blur(cv2.filter2D(dist, cv2.CV_8U, _SPATTER_EMBOSS), (3, 3)).astype(np.float32)
    m = liquid * dist
    peak = m.max()
    return (x + (mix / peak if peak > 0 else 0) * m[..., None] * _WATER) * 255


# name -> (function, parameter list indexed by severity); "added" marks the level 0 added here.
_REGISTRY = {
    "gaussian_noise": (_gaussian_noise, (0.05, 0.08, 0.12, 0.18, 0.26, 0.38)),
    "shot_noise": (_shot_noise, (150, 60, 25, 12, 5, 3)),
    "impulse_noise": (_impulse_noise, (0.02, 0.03, 0.06, 0.09, 0.17, 0.27)),  # added 0.02
    "defocus_blur": (_defocus_blur,  # added (2, 0.1)
                     ((2, 0.1), (3, 0.1), (4, 0.5), (6, 0.5), (8, 0.5), (10, 0.5))),
    "fog": (_fog, ((1.0, 2), (1.5, 2), (2.0, 2), (2.5, 1.7), (2.5, 1.5), (3.0, 1.4))),  # added 1.0
    "brightness": (_brightness, (15, 25, 50, 75, 100, 125)),  # added 15
    "contrast": (_contrast, (0.6, 0.4, 0.3, 0.2, 0.1, 0.05)),
    "pixelate": (_pixelate, (0.75, 0.6, 0.5, 0.4, 0.3, 0.25)),  # added 0.75
    "jpeg": (_jpeg, (30, 25, 18, 15, 10, 7)),  # added 30
    "speckle_noise": (_speckle_noise, (0.08, 0.15, 0.2, 0.35, 0.45, 0.6)),
    "gaussian_blur": (_gaussian_blur, (0.6, 1, 2, 3, 4, 6)),  # added 0.6
    "spatter": (_spatter, (
        (0.65, 0.3, 4, 0.69, 0.6, 0),  # added: ImageNet-C's level 1
        (0.65, 0.3, 3, 0.69, 0.6, 0),
        (0.65, 0.3, 3, 0.68, 0.6, 0),
        (0.65, 0.3, 2, 0.68, 0.5, 0),
        (0.65, 0.3, 1, 0.65, 1.5, 1),
        (0.67, 0.4, 1, 0.65, 1.5, 1),
    )),
    "saturate": (_saturate,  # added (0.6, 0)
                 ((0.6, 0), (0.3, 0), (0.1, 0), (2, 0), (5, 0.1), (20, 0.2))),
}

CORRUPTIONS: tuple[str, ...] = tuple(_REGISTRY)

# Severity is continuous: between two reference levels every parameter is interpolated, and past
# the last level the last step goes on linearly up to a cap, for kinds whose level 5 may not make
# a model fail (calibration searches up to here).  The cap is where the parameter runs out of
# range: contrast 0 (a flat image), one photon of shot noise, JPEG quality 1; 10 elsewhere.
SEVERITY_CAP = {kind: 10.0 for kind in CORRUPTIONS} | {"shot_noise": 6.0, "contrast": 6.0, "jpeg": 7.0}
PAPER_LEVELS = 5  # the paper's severities are 0..5
_ROUNDED = {"defocus_blur": (0,), "jpeg": (0,)}  # integer parameters (disk radius, quality)
_NEAREST = {"spatter": (5,)}  # discrete switches (mud) take the nearest level's value


def max_severity(kind: str) -> float:
    """The strongest severity of ``kind`` (reference levels are 0 .. 5, the rest extends them)."""
    if kind not in CORRUPTIONS:
        raise ValueError(f"unknown corruption {kind!r}; valid: {', '.join(CORRUPTIONS)}")
    return SEVERITY_CAP[kind]


def parameters(kind: str, severity: float):
    """The corruption's parameter at a continuous severity; integer levels give the reference's."""
    levels = _REGISTRY[kind][1]
    if float(severity).is_integer() and severity < len(levels):
        return levels[int(severity)]
    table = np.asarray(levels, np.float64).reshape(len(levels), -1)
    lower = min(int(severity), len(levels) - 2)
    value = table[lower] + (severity - lower) * (table[lower + 1] - table[lower])
    for i in _ROUNDED.get(kind, ()):
        value[i] = max(1.0, round(value[i]))
    for i in _NEAREST.get(kind, ()):
        value[i] = table[min(round(severity), len(levels) - 1), i]
    value = [int(v) if i in _ROUNDED.get(kind, ()) else float(v) for i, v in enumerate(value)]
    return value[0] if np.ndim(levels[0]) == 0 else tuple(value)


def corrupt(image: np.ndarray, kind: str, severity: float, rng: np.random.Generator) -> np.ndarray:
    """Return a new uint8 copy of the RGB ``image`` with corruption ``kind`` at ``severity``."""
    cap = max_severity(kind)
    is_number = isinstance(severity, (int, float, np.integer, np.floating)) and not isinstance(severity, bool)
    if not (is_number and 0 <= severity <= cap):
        raise ValueError(f"severity {severity!r} out of range for {kind!r}; valid: 0..{cap:g}")
    if not (isinstance(image, np.ndarray) and image.dtype == np.uint8
            and image.ndim == 3 and image.shape[2] == 3):
        got = (f"{image.dtype} array of shape {image.shape}" if isinstance(image, np.ndarray)
               else type(image).__name__)
        raise ValueError(f"image must be a uint8 array of shape (H, W, 3); got {got}")
    return np.clip(_REGISTRY[kind][0](image, parameters(kind, severity), rng), 0, 255).astype(np.uint8)
