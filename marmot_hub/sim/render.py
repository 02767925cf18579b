"""The rover's front camera: a pinhole pitched down at the floor, rendered by texture lookup.

The floor (albedo times a static light map, with the tape painted in) is baked once into a
top-down texture. Every pixel's ray hits the flat floor at a point that is fixed in the rover's
frame, so a frame is one rigid 2-D transform of those points and one `cv2.remap`; a few 3-D
objects (obstacles) are projected on top, then exposure flicker and sensor noise are added.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from marmot_hub.sim.circuits import Circuit

FLOOR_RGB = (199, 205, 200)  # light mint-grey lab floor: sensor noise puts ~2% of it in the tape mask
TAPE_RGB = (236, 142, 38)  # orange tape, inside the driving model's HSV mask (2,0,36)..(35,255,255)
WALL_RGB = (150, 150, 145)
PX_PER_M = 200  # texture resolution: 5 mm per texel
MARGIN = 2.5  # floor modelled beyond the circuit (m)


@dataclass(frozen=True)
class CameraConfig:
    """Front camera of the rover (pixels, metres, degrees); the image size is the case study's."""

    width: int
    height: int
    hfov_deg: float = 110.0
    mount_height: float = 0.3
    mount_forward: float = 0.2  # ahead of the rover's centre
    mount_left: float = 0.0  # left of the centre line (side cameras)
    pitch_deg: float = 50.0  # downwards
    noise_std: float = 2.5  # sensor noise (grey levels)
    flicker: float = 0.02  # frame-to-frame exposure variation (fraction)

    def ground_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Floor point (forward, left) in the rover frame hit by every pixel, and which pixels hit it."""
        f = (self.width / 2) / np.tan(np.radians(self.hfov_deg / 2))
        u, v = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        xn, yn = (u - self.width / 2) / f, (v - self.height / 2) / f
        p = np.radians(self.pitch_deg)
        ray_fwd, ray_left, ray_up = np.cos(p) - yn * np.sin(p), -xn, -np.sin(p) - yn * np.cos(p)
        hits = ray_up < -1e-3
        t = np.where(hits, self.mount_height / np.maximum(-ray_up, 1e-3), 0.0)
        return (self.mount_forward + t * ray_fwd).astype(np.float32), (self.mount_left + t * ray_left).astype(np.float32), hits

    def project(self, points_rover: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates and depth of 3-D points (forward, left, up) in the rover frame."""
        f = (self.width / 2) / np.tan(np.radians(self.hfov_deg / 2))
        p = np.radians(self.pitch_deg)
        rel = points_rover - np.array([self.mount_forward, self.mount_left, self.mount_height])
        axis, down = np.array([np.cos(p), 0, -np.sin(p)]), np.array([-np.sin(p), 0, -np.cos(p)])
        depth = rel @ axis
        right = -rel[:, 1]
        safe = np.maximum(depth, 1e-6)
        return np.stack([right / safe * f + self.width / 2, (rel @ down) / safe * f + self.height / 2], 1), depth


class FloorMap:
    """World metres <-> texel coordinates of the floor texture (x right, y up; rows go down)."""

    def __init__(self, circuit: Circuit):
        self.x0, self.y0, x1, self.y1 = circuit.bounds(MARGIN)
        self.shape = (int(np.ceil((self.y1 - self.y0) * PX_PER_M)), int(np.ceil((x1 - self.x0) * PX_PER_M)))

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64)
        return np.stack([(xy[..., 0] - self.x0) * PX_PER_M, (self.y1 - xy[..., 1]) * PX_PER_M], -1)

    def polyline(self, image: np.ndarray, points: np.ndarray, color, width_m: float, closed=False):
        """Anti-aliased stroke of a world polyline (sub-texel precise)."""
        pts = np.round(self.to_px(points) * 16).astype(np.int32)
        cv2.polylines(image, [pts], closed, color, max(1, int(round(width_m * PX_PER_M))), cv2.LINE_AA, shift=4)

    def distance_to(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) of every texel to a world polyline (for soft light patches)."""
        canvas = np.full(self.shape, 255, np.uint8)
        pts = np.round(self.to_px(points)).astype(np.int32)
        cv2.polylines(canvas, [pts], False, 0, 1)
        return cv2.distanceTransform(canvas, cv2.DIST_L2, 5) / PX_PER_M


class Floor:
    """Albedo and light map of the lab floor, edited by environmental anomalies, then baked."""

    def __init__(self, circuit: Circuit, seed: int):
        self.map = FloorMap(circuit)
        rng = np.random.default_rng(seed)
        h, w = self.map.shape
        coarse = cv2.resize(rng.normal(0, 1, (h // 50 + 2, w // 50 + 2)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
        grain = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 1.2)
        shade = 4.0 * coarse + 6.0 * grain
        self.albedo = np.clip(np.array(FLOOR_RGB, np.float32) + shade[..., None], 0, 255).astype(np.float32)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32) / PX_PER_M
        self.light = np.full((h, w), 0.92, np.float32)
        for _ in range(4):  # ceiling lamps: broad, gentle pools of light
            cy, cx, r = rng.uniform(0, h / PX_PER_M), rng.uniform(0, w / PX_PER_M), rng.uniform(1.5, 3.0)
            self.light += 0.08 * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * r * r))
        self._scuff(rng)
        tape = self.albedo.copy()
        for line in circuit.tapes:
            self.map.polyline(tape, line, TAPE_RGB, circuit.tape_width)
        self.albedo = tape

    def _scuff(self, rng: np.random.Generator, per_m2: float = 3.0):
        """Dark scuff marks from grey to brownish: distractors a real lab floor has. Dark enough
        (value < 113) that reducing brightness by 77 takes the brown ones out of the tape mask, and
        near-neutral ones whose noisy hue straddles the mask's hue limits."""
        h, w = self.map.shape
        marks = np.zeros((h, w, 3), np.float32)
        for _ in range(int(per_m2 * h * w / PX_PER_M**2)):
            centre = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
            axes = (int(rng.uniform(0.01, 0.05) * PX_PER_M), int(rng.uniform(0.005, 0.02) * PX_PER_M))
            residual, warm = rng.uniform(0.35, 0.55), rng.uniform(-0.05, 0.12)
            darken = 1 - residual * np.array([1.0, 1 - warm, 1 - 2 * warm])
            cv2.ellipse(marks, centre, axes, rng.uniform(0, 180), 0, 360, darken.tolist(), -1, cv2.LINE_AA)
        self.albedo *= 1 - cv2.GaussianBlur(marks, (0, 0), 1.5)

    def copy(self) -> Floor:
        """An independent copy to edit (anomalies), sharing the texel map."""
        other = object.__new__(Floor)
        other.map, other.albedo, other.light = self.map, self.albedo.copy(), self.light.copy()
        return other

    def bake(self) -> np.ndarray:
        return np.clip(self.albedo * self.light[..., None], 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class Box:
    """An upright box standing on the floor (world metres), e.g. an obstacle on the road."""

    centre: tuple[float, float]
    yaw: float
    size: tuple[float, float, float]  # length, width, height
    rgb: tuple[int, int, int]

    def faces(self) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """World corners of its five visible faces, with an outward normal and a shading factor."""
        hl, hw, h = self.size[0] / 2, self.size[1] / 2, self.size[2]
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        corners = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]]) @ np.array([[c, s], [-s, c]]) + self.centre
        bottom = np.hstack([corners, np.zeros((4, 1))])
        top = np.hstack([corners, np.full((4, 1), h)])
        out = [(top, np.array([0.0, 0.0, 1.0]), 1.0)]
        for i in range(4):
            j = (i + 1) % 4
            quad = np.array([bottom[i], bottom[j], top[j], top[i]])
            mid = (corners[i] + corners[j]) / 2 - self.centre
            normal = np.append(mid / np.linalg.norm(mid), 0.0)
            out.append((quad, normal, 0.6 + 0.3 * abs(normal[0])))
        return out


class Renderer:
    """Renders the front-camera frame at any rover pose on a baked floor, plus boxes."""

    def __init__(self, floor: Floor, camera: CameraConfig, boxes: tuple[Box, ...] = ()):
        self.camera, self.boxes, self.map = camera, boxes, floor.map
        self.texture = floor.bake()
        gx, gy, self.hits = camera.ground_points()
        self.gx, self.gy = gx * PX_PER_M, gy * PX_PER_M
        self.floor_rgb = tuple(int(v * 0.92) for v in FLOOR_RGB)  # beyond the modelled floor
        self._mapx = np.empty_like(self.gx)
        self._mapy = np.empty_like(self.gy)
        bank = np.random.default_rng(0).normal(0, camera.noise_std, (8, camera.height + 16, camera.width + 16, 3))
        self._noise = (np.clip(bank, 0, 255).astype(np.uint8), np.clip(-bank, 0, 255).astype(np.uint8))

    def clean(self, pose) -> np.ndarray:
        """Noise-free RGB frame (H, W, 3) uint8 at pose (x, y, yaw)."""
        x, y, yaw = pose
        c, s = np.float32(np.cos(yaw)), np.float32(np.sin(yaw))
        np.multiply(self.gx, c, out=self._mapx)
        self._mapx -= self.gy * s
        self._mapx += np.float32((x - self.map.x0) * PX_PER_M)
        np.multiply(self.gx, -s, out=self._mapy)
        self._mapy -= self.gy * c
        self._mapy += np.float32((self.map.y1 - y) * PX_PER_M)
        frame = cv2.remap(self.texture, self._mapx, self._mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=self.floor_rgb)
        frame[~self.hits] = WALL_RGB
        for box in self.boxes:
            self._draw_box(frame, box, pose)
        return frame

    def _draw_box(self, frame: np.ndarray, box: Box, pose):
        x, y, yaw = pose
        c, s = np.cos(yaw), np.sin(yaw)
        to_rover = np.array([[c, -s], [s, c]])
        cam_world = np.array([x, y]) + self.camera.mount_forward * np.array([c, s])
        faces = []
        for quad, normal, shade in box.faces():
            centre = quad.mean(0)
            view = np.append(cam_world, self.camera.mount_height) - centre
            if view @ normal <= 0:
                continue  # faces away from the camera
            local = np.hstack([(quad[:, :2] - [x, y]) @ to_rover, quad[:, 2:]])
            px, depth = self.camera.project(local)
            if (depth < 0.02).any():
                continue  # too close to or behind the lens
            faces.append((float(depth.mean()), px, shade))
        for _, px, shade in sorted(faces, key=lambda f: -f[0]):
            color = tuple(int(v * shade) for v in box.rgb)
            cv2.fillConvexPoly(frame, np.round(px * 16).astype(np.int32), color, cv2.LINE_AA, shift=4)

    def render(self, pose, rng: np.random.Generator, exposure: float = 1.0) -> np.ndarray:
        """Camera frame: clean render, exposure (episode level and flicker), sensor noise."""
        gain = exposure * (1.0 + self.camera.flicker * rng.standard_normal())
        frame = cv2.convertScaleAbs(self.clean(pose), alpha=gain)
        k, dy, dx = rng.integers(0, 8), rng.integers(0, 16), rng.integers(0, 16)
        crop = (k, slice(dy, dy + self.camera.height), slice(dx, dx + self.camera.width))
        return cv2.subtract(cv2.add(frame, self._noise[0][crop]), self._noise[1][crop])
