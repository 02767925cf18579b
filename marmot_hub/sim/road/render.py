"""The car's cameras on a road track: the ground by texture lookup, sky and hills by azimuth, trees
as billboards, and the weather in the world.

As in the lab renderer, every ground pixel's ray hits the flat ground at a point fixed in the car's
frame, so the ground is one rigid 2-D transform and a `cv2.remap` (a 4x coarser texture beyond
FAR_M, where the fine one would shimmer). Rows depend only on distance (the camera does not roll),
so near and far are two bands of rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from marmot_hub.sim.render import CameraConfig
from marmot_hub.sim.road.track import RoadTrack, RoadTrackSpec, get_track
from marmot_hub.sim.road.weather import CLEAR_VISIBILITY, Weather

PX_PER_M = 8  # ground texture resolution
FAR_SCALE = 4
FAR_M = 25.0
MARGIN = 90.0  # grass modelled around the track (m)
LAKE_SHORE = 24.0  # m from the centre line, inside the loop, where the lake begins
RGB = {
    "grass": (88, 128, 60), "asphalt": (96, 96, 100), "verge": (170, 152, 114), "line": (236, 236, 228),
    "kerb_red": (196, 44, 38), "kerb_white": (236, 236, 236), "water": (54, 96, 134), "shore": (198, 184, 142),
    "sky_top": (92, 146, 214), "sky_horizon": (196, 218, 236), "overcast": (178, 182, 188), "hills": (92, 118, 104),
    "trunk": (86, 64, 44), "crown": (46, 92, 42), "snow": (236, 240, 244), "hood": (34, 37, 44),
}
TREES_PER_HECTARE = 6.0
TREE_RANGE = 150.0  # m: trees farther away are lost in the haze
PARTICLE_LAYERS_PER_SECOND = 30  # rain or snow: a new layer of falling particles this often


@dataclass(frozen=True)
class Ground:
    """Baked ground textures (fine, coarse) and what covers each texel."""

    near: np.ndarray
    far: np.ndarray
    origin: tuple[float, float]  # world (x0, y1) of texel (0, 0)
    trees: np.ndarray  # (T, 4): x, y, height, crown radius


def _px(xy, origin) -> np.ndarray:
    xy = np.asarray(xy, np.float64)
    return np.stack([(xy[..., 0] - origin[0]) * PX_PER_M, (origin[1] - xy[..., 1]) * PX_PER_M], -1)


def _stroke(image, points, rgb, width_m: float, origin, closed=False):
    pts = np.round(_px(points, origin) * 16).astype(np.int32)
    cv2.polylines(image, [pts], closed, rgb, max(1, int(round(width_m * PX_PER_M))), cv2.LINE_AA, shift=4)


def _dashes(track: RoadTrack, lateral: float, on: float, period: float, mask=None) -> list[np.ndarray]:
    """Polylines `on` metres long every `period` metres along the track at a lateral offset."""
    line = track.centre + lateral * track.normal
    n, k, step = len(line), int(round(on / 0.5)), int(round(period / 0.5))
    return [line[i:i + k + 1] for i in range(0, n - k, step) if mask is None or mask[i:i + k + 1].all()]


def bake_ground(track: RoadTrack, weather: Weather | None) -> Ground:
    """The ground around a track under a weather (wet road, snow cover), with its trees (seeded);
    the same whichever way the track is driven."""
    return _bake(track.name, track.spec, weather)


@lru_cache(maxsize=6)
def _bake(name: str, spec: RoadTrackSpec, weather: Weather | None) -> Ground:
    track = get_track(name, spec)
    x0, y0, x1, y1 = track.bounds(MARGIN)
    origin, shape = (x0, y1), (int(np.ceil((y1 - y0) * PX_PER_M)), int(np.ceil((x1 - x0) * PX_PER_M)))
    rng = np.random.default_rng(spec.seed + 1)
    centre_px = np.round(_px(track.centre, origin)).astype(np.int32)
    canvas = np.full(shape, 255, np.uint8)
    cv2.polylines(canvas, [centre_px], True, 0, 1)
    dist = cv2.distanceTransform(canvas, cv2.DIST_L2, 5) / PX_PER_M
    inside = cv2.fillPoly(np.zeros(shape, np.uint8), [centre_px], 1).astype(bool)
    h, w = shape
    coarse = cv2.resize(rng.normal(0, 1, (h // 48 + 2, w // 48 + 2)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    grain = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), 1.0)
    shore = LAKE_SHORE + 4.0 * coarse
    cover = {"water": inside & (dist > shore), "shore": inside & (dist > shore - 3) & (dist <= shore),
             "verge": (dist >= spec.lane_width) & (dist < spec.lane_width + 1.3), "asphalt": dist < spec.lane_width}
    albedo = np.empty((h, w, 3), np.float32)
    albedo[:] = RGB["grass"]
    for name in ("water", "shore", "verge", "asphalt"):
        albedo[cover[name]] = RGB[name]
    albedo *= (1 + 0.07 * coarse + 0.05 * grain)[..., None]
    albedo = np.clip(albedo, 0, 255).astype(np.uint8)
    half = spec.lane_width - 0.3
    for side in (1, -1):
        _stroke(albedo, track.centre + side * half * track.normal, RGB["line"], 0.15, origin, closed=True)
        kerbed = np.abs(track.curvature) > spec.kerb_curvature
        for j, piece in enumerate(_dashes(track, side * (spec.lane_width + 0.35), 1.5, 1.5, kerbed)):
            _stroke(albedo, piece, RGB["kerb_red" if j % 2 else "kerb_white"], 0.7, origin)
    for piece in _dashes(track, 0.0, 3.0, 9.0):
        _stroke(albedo, piece, RGB["line"], 0.12, origin)
    albedo = _weathered(albedo, cover, weather, rng).astype(np.uint8)
    far = cv2.resize(albedo, (w // FAR_SCALE, h // FAR_SCALE), interpolation=cv2.INTER_AREA)
    return Ground(albedo, far, origin, _plant_trees(track, dist, cover["water"] | cover["shore"], origin, rng))


def _weathered(albedo: np.ndarray, cover: dict, weather: Weather | None, rng) -> np.ndarray:
    """Rain wets the road (a sheen of the sky) and darkens the verges; snow covers the grass and
    verges, and the road in patches."""
    if weather is None or weather.kind not in ("rain", "snow"):
        return albedo
    out = albedo.astype(np.float32)
    if weather.kind == "rain":  # the wet road mirrors the grey sky: its markings lose contrast
        out *= 1 - 0.1 * weather.level
        out[cover["verge"]] *= 1 - 0.3 * weather.level
        sheen = 0.6 * weather.level
        out[cover["asphalt"]] = (1 - sheen) * out[cover["asphalt"]] + sheen * np.array(RGB["overcast"], np.float32)
        return out
    h, w = albedo.shape[:2]
    patches = cv2.resize(rng.uniform(0, 1, (h // 16 + 2, w // 16 + 2)).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    amount = np.where(cover["asphalt"], 0.6 * weather.level * patches, np.where(cover["water"], 0.0, 0.95 * weather.level))
    return out + amount[..., None] * (np.array(RGB["snow"], np.float32) - out)


def _plant_trees(track: RoadTrack, dist, wet, origin, rng) -> np.ndarray:
    """Trees on the grass, kept clear of the road and the lake."""
    x0, y0, x1, y1 = track.bounds(MARGIN)
    n = int(TREES_PER_HECTARE * (x1 - x0) * (y1 - y0) / 10_000)
    xy = np.stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)], 1)
    col, row = np.clip(_px(xy, origin).astype(int), 0, np.array(dist.shape[::-1]) - 1).T
    keep = (dist[row, col] > track.spec.lane_width + 7) & ~wet[row, col]
    return np.column_stack([xy, rng.uniform(6, 12, n), rng.uniform(2.0, 3.6, n)])[keep]


def _hills(seed: int, bins: int = 1024) -> np.ndarray:
    """Elevation (rad) of the hills on the horizon by azimuth bin: a smooth seeded skyline."""
    rng = np.random.default_rng(seed + 2)
    raw = cv2.resize(rng.normal(0, 1, (1, bins // 32)).astype(np.float32), (bins, 1), interpolation=cv2.INTER_CUBIC)[0]
    return 0.025 + 0.012 * raw + 0.004 * np.sin(np.linspace(0, 12 * np.pi, bins))


def _particles(shape, weather: Weather | None, seed: int, banks: int = 8) -> np.ndarray | None:
    """Falling rain streaks or snow flakes in front of the camera, as additive layers (one per frame)."""
    if weather is None or weather.kind not in ("rain", "snow"):
        return None
    rng = np.random.default_rng(seed + 3)
    h, w = shape
    layers = np.zeros((banks, h, w, 3), np.uint8)
    count = int((1200 if weather.kind == "rain" else 500) * weather.level)
    for layer in layers:
        for _ in range(count):
            u, v, near = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(0.3, 1.0)
            if weather.kind == "rain":
                length = 6 + 16 * near
                cv2.line(layer, (int(u), int(v)), (int(u - 0.15 * length), int(v + length)), (int(90 * near),) * 3, 1, cv2.LINE_AA)
            else:
                cv2.circle(layer, (int(u), int(v)), int(1 + 2 * near), (int(200 * near),) * 3, -1, cv2.LINE_AA)
    return layers


def _droplets(shape, weather: Weather | None, seed: int) -> np.ndarray | None:
    """Rain drops on the windscreen in front of the camera (a mask): where they sit, the view is
    blurred as through a lens of water."""
    if weather is None or weather.kind != "rain":
        return None
    rng = np.random.default_rng(seed + 4)
    h, w = shape
    mask = np.zeros((h, w), np.uint8)
    for _ in range(int(90 * weather.level)):
        cv2.circle(mask, (int(rng.uniform(0, w)), int(rng.uniform(0, h))), int(rng.uniform(3, 12)), 1, -1)
    return mask


class RoadRenderer:
    """Renders one camera's frame at any car pose and time on a baked ground, under a weather."""

    def __init__(self, track: RoadTrack, camera: CameraConfig, weather: Weather | None, ground: Ground):
        self.camera, self.weather, self.ground = camera, weather, ground
        h, w = camera.height, camera.width
        gx, gy, hits = camera.ground_points()
        self.first = int(np.argmax(hits.all(1)))  # first row that sees the ground (no roll: whole rows)
        dist = np.sqrt((gx - camera.mount_forward) ** 2 + (gy - camera.mount_left) ** 2 + camera.mount_height**2)
        split = self.first + int(np.argmax(dist[self.first:, w // 2] < FAR_M))
        self.bands = []
        for rows, texture, scale in ((slice(self.first, split), ground.far, PX_PER_M / FAR_SCALE), (slice(split, h), ground.near, PX_PER_M)):
            self.bands.append((rows, texture, scale, np.dstack([gx[rows], gy[rows]]) * np.float32(scale)))
        f = (w / 2) / np.tan(np.radians(camera.hfov_deg / 2))
        u, v = np.arange(w) + 0.5 - w / 2, np.arange(self.first) + 0.5 - h / 2
        self.azimuth = -np.arctan(u / f)  # left of the camera's axis is positive
        self.elevation = np.radians(-camera.pitch_deg) - np.arctan(v / f)
        hills = _hills(track.spec.seed)
        overcast = 0.0 if weather is None else weather.overcast
        t = np.clip(self.elevation / 0.5, 0, 1)[:, None, None]
        sky = (1 - t) * np.array(RGB["sky_horizon"]) + t * np.array(RGB["sky_top"])
        sky = (1 - overcast) * sky + overcast * np.array(RGB["overcast"])
        # sky and hills over the horizon by azimuth bin, looked up per column
        self.panorama = np.where((self.elevation[:, None] < hills[None])[..., None], np.array(RGB["hills"]), sky).astype(np.uint8)
        visibility = CLEAR_VISIBILITY if weather is None else weather.visibility
        depth = np.where(hits, dist, 3000.0)
        self.fog_amount = (1 - np.exp(-depth / visibility)).astype(np.float32)
        if weather is not None and weather.kind == "fog":
            self.fog_amount[: self.first] = min(1.0, 1.2 * weather.level)
        else:
            self.fog_amount[: self.first] = 0.0
        self.fog_rgb = (0.55 * np.array(RGB["overcast"]) + 0.45 * np.array(RGB["sky_horizon"])).astype(np.float32)
        self._fog_image = np.broadcast_to(self.fog_rgb.astype(np.uint8), (h, w, 3)).copy()
        self.clear_amount = 1 - self.fog_amount
        self.fog_rows = slice(0, h) if visibility < CLEAR_VISIBILITY else slice(self.first, split)  # clear: far haze only
        lateral = np.abs(np.arctan2(gy - camera.mount_left, gx - camera.mount_forward))
        self.headlight = np.where(hits & (dist > 2), np.exp(-dist / 22) * np.exp(-((lateral / 0.4) ** 2)), 0).astype(np.float32)
        self.particles = _particles((h, w), weather, track.spec.seed)
        self.droplets = _droplets((h, w), weather, track.spec.seed)
        self.hood = ((w // 2, h + int(0.3 * h)), (int(0.75 * w), int(0.47 * h)))  # the car's bonnet: centre, axes
        bank = np.random.default_rng(0).normal(0, camera.noise_std, (8, h + 16, w + 16, 3))
        self._noise = (np.clip(bank, 0, 255).astype(np.uint8), np.clip(-bank, 0, 255).astype(np.uint8))

    def clean(self, pose, time_s: float = 0.0) -> np.ndarray:
        """Noise-free RGB frame (H, W, 3) uint8 at pose (x, y, yaw) and time of the run."""
        x, y, yaw = pose
        c, s = np.float32(np.cos(yaw)), np.float32(np.sin(yaw))
        frame = np.empty((self.camera.height, self.camera.width, 3), np.uint8)
        ox, oy = self.ground.origin
        for rows, texture, scale, points in self.bands:  # texel = rigid transform of the pixel's ground point
            to_texel = np.array([[c, -s, (x - ox) * scale], [-s, -c, (oy - y) * scale]], np.float32)
            cv2.remap(texture, cv2.transform(points, to_texel), None, cv2.INTER_LINEAR, dst=frame[rows],
                      borderMode=cv2.BORDER_CONSTANT, borderValue=RGB["grass"])
        bins = ((yaw + self.azimuth) / (2 * np.pi) * self.panorama.shape[1]).astype(np.intp) % self.panorama.shape[1]
        np.take(self.panorama, bins, axis=1, out=frame[: self.first])
        rows = self.fog_rows
        cv2.blendLinear(frame[rows], self._fog_image[rows], self.clear_amount[rows], self.fog_amount[rows], dst=frame[rows])
        self._draw_trees(frame, pose)
        daylight = 1.0 if self.weather is None else self.weather.daylight(time_s)
        if daylight < 1.0:
            light = daylight + (1 - daylight) * self.headlight
            frame = cv2.blendLinear(frame, np.zeros_like(frame), light, 1 - light)
        if self.droplets is not None:
            cv2.copyTo(cv2.blur(frame, (13, 13)), self.droplets, frame)
        if self.particles is not None:
            cv2.add(frame, self.particles[int(time_s * PARTICLE_LAYERS_PER_SECOND) % len(self.particles)], dst=frame)
        cv2.ellipse(frame, *self.hood, 0, 180, 360, [daylight * v for v in RGB["hood"]], -1)
        return frame

    def _draw_trees(self, frame: np.ndarray, pose):
        """Trunk and crown of every tree ahead, far to near, faded by the fog at its distance."""
        x, y, yaw = pose
        c, s = np.cos(yaw), np.sin(yaw)
        trees = self.ground.trees
        rel = trees[:, :2] - [x, y]
        fwd, left = rel @ [c, s], rel @ [-s, c]
        ahead = (fwd > 4) & (fwd < TREE_RANGE) & (np.abs(left) < fwd * np.tan(np.radians(self.camera.hfov_deg / 2)) + 4)
        if not ahead.any():
            return
        t = trees[ahead]
        base = np.column_stack([fwd[ahead], left[ahead], np.zeros(len(t))])
        top = base + np.column_stack([np.zeros((len(t), 2)), 0.7 * t[:, 2]])
        px_base, depth = self.camera.project(base)
        px_top, _ = self.camera.project(top)
        focal = (self.camera.width / 2) / np.tan(np.radians(self.camera.hfov_deg / 2))
        fade = (1 - np.exp(-depth / (CLEAR_VISIBILITY if self.weather is None else self.weather.visibility)))[:, None]
        trunk = ((1 - fade) * RGB["trunk"] + fade * self.fog_rgb).astype(int).tolist()
        crown = ((1 - fade) * RGB["crown"] + fade * self.fog_rgb).astype(int).tolist()
        size = focal / depth
        radius = np.maximum(1, t[:, 3] * size).astype(int).tolist()
        width = np.maximum(1, 0.5 * size).astype(int).tolist()
        base, top = px_base.astype(int).tolist(), px_top.astype(int).tolist()
        for i in np.argsort(-depth).tolist():
            cv2.line(frame, base[i], top[i], trunk[i], width[i])
            cv2.circle(frame, top[i], radius[i], crown[i], -1, cv2.LINE_AA)

    def render(self, pose, rng: np.random.Generator, time_s: float = 0.0) -> np.ndarray:
        """Camera frame: clean render plus sensor noise (where the camera has any)."""
        frame = self.clean(pose, time_s)
        if not self.camera.noise_std:
            return frame
        k, dy, dx = rng.integers(0, 8), rng.integers(0, 16), rng.integers(0, 16)
        crop = (k, slice(dy, dy + self.camera.height), slice(dx, dx + self.camera.width))
        return cv2.subtract(cv2.add(frame, self._noise[0][crop]), self._noise[1][crop])
