"""Wireframe drawings of obstacles and of the airframe for :mod:`flowtrack.sim.recording.writer`.

Obstacle shapes are relative to their anchor, the airframe is in body axes; metres.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from flowtrack.planner.avoidance.surrogate import superellipsoid_radial_points
from flowtrack.planner.types import ObstacleGeometry, Shape

# The airframe is drawn far larger than a real 3 m UAV so that its attitude can be read on a
# scene a kilometre across.
BODY_LENGTH_M = 20.0
WIREFRAME_SEGMENTS = 32  # points per circle of a wireframe
SUPERELLIPSOID_LINES = 12  # meridians and parallels of a superellipsoid wireframe


def _circle(radius_m: float, z_m: float, n: int = WIREFRAME_SEGMENTS) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, n + 1)
    return np.column_stack([radius_m * np.cos(a), radius_m * np.sin(a), np.full_like(a, z_m)])


def _cone_strips(radius_m: float, height_m: float) -> list[np.ndarray]:
    """Wireframe of a cone, base centre at the origin, apex at (0, 0, height)."""
    strips = [_circle(radius_m * (1.0 - f), f * height_m) for f in (0.0, 0.25, 0.5, 0.75)]
    apex = np.array([0.0, 0.0, height_m])
    for a in np.linspace(0.0, 2.0 * np.pi, 12, endpoint=False):
        strips.append(np.array([[radius_m * np.cos(a), radius_m * np.sin(a), 0.0], apex]))
    return strips


def superellipsoid_strips(geometry: ObstacleGeometry) -> list[np.ndarray]:
    n = SUPERELLIPSOID_LINES
    lon = np.linspace(0.0, 2.0 * np.pi, WIREFRAME_SEGMENTS + 1)
    lat = np.linspace(-np.pi / 2.0, np.pi / 2.0, WIREFRAME_SEGMENTS + 1)
    rings = []
    for phi in np.linspace(-np.pi / 2.0, np.pi / 2.0, n + 1)[1:-1]:  # parallels
        rings.append(
            np.column_stack([np.cos(phi) * np.cos(lon), np.cos(phi) * np.sin(lon), np.full_like(lon, np.sin(phi))])
        )
    for lam in np.linspace(0.0, np.pi, n // 2, endpoint=False):  # full meridian circles
        half = np.column_stack([np.cos(lat) * np.cos(lam), np.cos(lat) * np.sin(lam), np.sin(lat)])
        other = np.column_stack([np.cos(lat) * np.cos(lam + np.pi), np.cos(lat) * np.sin(lam + np.pi), np.sin(lat)])[
            ::-1
        ]
        rings.append(np.vstack([half, other]))
    return [superellipsoid_radial_points(geometry.semi_axes_m, geometry.exponents, d) for d in rings]


def obstacle_archetype(geometry: ObstacleGeometry, color: tuple[int, int, int]):
    """The Rerun archetype of one obstacle's true shape, relative to its anchor (ENU, m)."""
    wire = rr.components.FillMode.MajorWireframe
    if geometry.shape is Shape.SPHERE:
        r = geometry.radius_m
        return rr.Ellipsoids3D(half_sizes=[[r, r, r]], centers=[[0, 0, 0]], colors=[color], fill_mode=wire)
    if geometry.shape is Shape.ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[geometry.semi_axes_m], centers=[[0, 0, 0]], colors=[color], fill_mode=wire)
    if geometry.shape is Shape.CYLINDER:
        h = geometry.height_m
        return rr.Cylinders3D(
            lengths=[h], radii=[geometry.radius_m], centers=[[0, 0, h / 2.0]], colors=[color], fill_mode=wire
        )
    if geometry.shape is Shape.CONE:
        return rr.LineStrips3D(_cone_strips(geometry.radius_m, geometry.height_m), colors=[color])
    if geometry.shape is Shape.BOX:
        lx, ly, lz = geometry.size_m
        return rr.Boxes3D(
            half_sizes=[[lx / 2.0, ly / 2.0, lz / 2.0]],
            centers=[[0, 0, lz / 2.0]],
            rotation_axis_angles=[rr.RotationAxisAngle(axis=[0, 0, 1], radians=geometry.yaw_rad)],
            colors=[color],
            fill_mode=wire,
        )
    if geometry.shape is Shape.SUPERELLIPSOID:
        return rr.LineStrips3D(superellipsoid_strips(geometry), colors=[color])
    raise ValueError(f"no drawing for obstacle shape {geometry.shape}")


def airframe_strips() -> list[np.ndarray]:
    """Body axes x forward, y left, z up: fuselage, wing, tailplane and fin (fin shows 'up')."""
    L = BODY_LENGTH_M
    return [
        np.array([[-0.5 * L, 0, 0], [0.5 * L, 0, 0]]),
        np.array([[0.05 * L, -0.6 * L, 0], [0.05 * L, 0.6 * L, 0]]),
        np.array([[-0.45 * L, -0.2 * L, 0], [-0.45 * L, 0.2 * L, 0]]),
        np.array([[-0.45 * L, 0, 0], [-0.5 * L, 0, 0.25 * L]]),
    ]
