"""A small rover: unicycle kinematics stepped once per camera frame, front wheels for the out-of-bounds rule."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marmot_hub.sim.circuits import Circuit


@dataclass(frozen=True)
class RoverConfig:
    """Command limits and wheel geometry of the rover (m, m/s, rad/s)."""

    max_linear: float = 0.4
    max_angular: float = 2.0
    front_axle: float = 0.15  # front wheels ahead of the rover's centre
    half_track: float = 0.18  # front wheels either side of the centre line
    slip: float = 0.03  # relative speed noise of the wheels (seeded), so repeated drives differ

    def clip(self, linear: float, angular: float) -> tuple[float, float]:
        return float(np.clip(linear, 0.0, self.max_linear)), float(np.clip(angular, -self.max_angular, self.max_angular))


def step(pose: np.ndarray, linear: float, angular: float, dt: float) -> np.ndarray:
    """Exact unicycle motion for dt at constant (linear, angular): an arc, or a straight line."""
    x, y, yaw = pose
    if abs(angular) < 1e-9:
        return np.array([x + linear * dt * np.cos(yaw), y + linear * dt * np.sin(yaw), yaw])
    r, new_yaw = linear / angular, yaw + angular * dt
    return np.array([x + r * (np.sin(new_yaw) - np.sin(yaw)), y - r * (np.cos(new_yaw) - np.cos(yaw)), new_yaw])


def front_wheels(pose: np.ndarray, rover: RoverConfig = RoverConfig()) -> np.ndarray:
    """World positions (2, 2) of the left and right front wheels."""
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    ahead = np.array([x, y]) + rover.front_axle * np.array([c, s])
    side = rover.half_track * np.array([-s, c])
    return np.stack([ahead + side, ahead - side])


def is_out_of_bounds(circuit: Circuit, pose: np.ndarray, rover: RoverConfig = RoverConfig()) -> bool:
    """Paper's rule: both front wheels beyond a boundary line (past the tape's outer edge)."""
    return all(abs(circuit.locate(w)[1]) > circuit.boundary for w in front_wheels(pose, rover))
