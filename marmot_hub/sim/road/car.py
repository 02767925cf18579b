"""The Udacity car: kinematic-bicycle steering, speed from throttle and drag, and ThirdEye's drive
loop, which sets the throttle from the steering and the speed (tsigalko18/ase22 `drive`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marmot_hub.sim.vehicle import step

MPH = 2.23693629  # mph per m/s: the Udacity simulator of ThirdEye's time reports speed in mph (CarController.CurrentSpeed)


@dataclass(frozen=True)
class CarConfig:
    """Geometry and limits of the car; steering is Udacity's: in [-1, 1], right positive."""

    wheelbase: float = 2.6  # m
    max_steer_deg: float = 25.0  # wheel angle at steering 1
    max_accel: float = 3.0  # m/s^2 at full throttle
    max_brake: float = 6.0  # m/s^2 at throttle -1
    drag: float = 0.0593  # 1/s: under the drive loop the car settles at 30 mph on a straight, the Udacity car's top speed
    max_speed_mph: float = 35.0  # ThirdEye's MAX_SPEED ("capped at 35 mph"), the drive loop's speed limit
    min_speed_mph: float = 10.0  # ThirdEye's MIN_SPEED, the limit while the car is faster than MAX_SPEED
    slip: float = 0.02  # relative speed noise (seeded), so repeated drives differ

    @staticmethod
    def clip(steering: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(steering, np.float32), -1.0, 1.0)

    def throttle(self, steering: float, speed_mph: float, speed_cap: float = 1.0) -> float:
        """ThirdEye's `1 - steering^2 - (speed / speed_limit)^2`. A supervisor's speed cap scales both
        limits; at 0 the car brakes fully."""
        top, low = self.max_speed_mph * speed_cap, self.min_speed_mph * speed_cap
        if top == 0:
            return -1.0
        limit = low if speed_mph > top else top
        return float(1.0 - steering**2 - (speed_mph / limit) ** 2)

    def step(self, pose: np.ndarray, speed: float, steering: float, throttle: float, dt: float, rng) -> tuple[np.ndarray, float]:
        """Pose and speed (m/s) after dt; a throttle below -1 (ThirdEye's loop over a speed limit) brakes fully."""
        accel = self.max_accel * throttle if throttle >= 0 else self.max_brake * max(throttle, -1.0)
        speed = max(0.0, speed + (accel - self.drag * speed) * dt)
        moved = speed * (1 + self.slip * rng.standard_normal())
        yaw_rate = -moved * np.tan(np.radians(steering * self.max_steer_deg)) / self.wheelbase
        return step(pose, moved, yaw_rate, dt), speed
