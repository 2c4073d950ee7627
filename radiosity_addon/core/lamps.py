"""Point, spot and area lights as arrays, so that one call handles many (no bpy): a
level's lamps at many points are then a few large numpy calls, not one small call per
lamp, whose fixed cost was most of the time of the direct light with many lamps."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .geometry import luminance, normalize, orthonormal_frames, uniform_disk
from .sampling import pattern_count
from .scene import AreaLight, PointLight, SpotLight
from .strata import Strata


@dataclass(frozen=True)
class LampTable:
    """One row per light of a scene; the rows of lights that are not point or spot
    lights (``point_like`` False) are unused."""

    point_like: np.ndarray  # (L,) bool
    position: np.ndarray  # (L, 3)
    intensity: np.ndarray  # (L, 3) W/sr
    radius: np.ndarray  # (L,)
    spot: np.ndarray  # (L,) bool
    direction: np.ndarray  # (L, 3) a spot's axis
    cos_half: np.ndarray  # (L,)
    smooth: np.ndarray  # (L,) (1 - cos_half) × blend: the width of the cone's edge

    @classmethod
    def of(cls, lights: list) -> LampTable:
        n = len(lights)
        table = cls(np.zeros(n, bool), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n),
                    np.zeros(n, bool), np.tile([0.0, 0.0, -1.0], (n, 1)), np.full(n, -1.0),
                    np.zeros(n))
        for i, x in enumerate(lights):
            if not isinstance(x, (PointLight, SpotLight)):
                continue
            table.point_like[i] = True
            table.position[i] = x.position
            table.intensity[i] = x.intensity
            table.radius[i] = x.radius
            if isinstance(x, SpotLight):
                table.spot[i] = True
                table.direction[i] = normalize(np.asarray(x.direction, float))
                table.cos_half[i] = x.cos_half_angle
                table.smooth[i] = (1.0 - x.cos_half_angle) * x.blend
        return table

    def cone(self, which: np.ndarray, to_point: np.ndarray) -> np.ndarray:
        """(r, k) float32 spot cones of rows ``which`` (r,) along unit ``to_point``
        (r, k, 3); 1 for point lights."""
        cos_t = np.matmul(to_point, self.direction[which].astype(np.float32)[:, :, None])[..., 0]
        f = cone(cos_t, self.cos_half[which][:, None], self.smooth[which][:, None])
        return np.where(self.spot[which][:, None], f, 1.0).astype(np.float32)

    def unshadowed(self, which: np.ndarray, p: np.ndarray, n: np.ndarray) -> np.ndarray:
        """(r,) luminance of the irradiance lights ``which`` (r,) would give points ``p``
        (normals ``n``) with nothing in the way (``direct.unshadowed`` for many lamps)."""
        d = self.position[which] - p
        r2 = np.einsum("ij,ij->i", d, d)
        r = np.sqrt(r2)
        w = d / np.maximum(r, 1e-30)[:, None]
        radius = self.radius[which]
        # a sphere light is seen past the horizon by its radius
        cos = np.einsum("ij,ij->i", w, n) + radius / np.maximum(r, np.maximum(radius, 1e-30))
        e = self._brightness[which] * np.maximum(cos, 0) / np.maximum(r2, radius**2 + 1e-30)
        spot = np.flatnonzero(self.spot[which])
        if len(spot):
            ws = which[spot]
            e[spot] *= cone(-np.einsum("ij,ij->i", w[spot], self.direction[ws]),
                            self.cos_half[ws], self.smooth[ws])
        return e

    @cached_property
    def _brightness(self) -> np.ndarray:
        """(L,) luminance of each light's intensity."""
        return luminance(self.intensity)

    def offsets(self, which: np.ndarray, p: np.ndarray, samples: int,
                patterns) -> np.ndarray:
        """(r, k, 3) float32 from points ``p`` (r, 3) to points on lights ``which``: the
        centre of a point light (k = 1), or for lights that all have a radius, points
        on the disk facing each receiver (Cycles' sphere light), k = samples / 4, their
        stratified sets from ``patterns(count)`` → (uv (P, k, 2), pick (r,))."""
        f32 = np.float32
        vec = (self.position[which] - p).astype(f32)[:, None, :]
        radius = self.radius[which]
        if not (radius > 0).any():
            return vec
        count = max(1, samples // 4)
        t, s = orthonormal_frames(normalize(vec[:, 0].astype(float)))
        uv, pick = patterns(count)
        # Map the few patterns to the unit disk, not every row's copy of them: the same
        # points, scaled by each light's radius
        disk = uniform_disk(uv).astype(f32)
        d = np.take(disk, pick, axis=0) * radius.astype(f32)[:, None, None]  # (r, k, 2)
        t, s = t.astype(f32)[:, None], s.astype(f32)[:, None]
        return vec + (d[..., 0:1] * t + d[..., 1:2] * s)


@dataclass(frozen=True)
class AreaTable:
    """One row per light of a scene; the rows of lights that are not area lights
    (``area_light`` False) are unused. A rectangle spans centre ± u·size_u/2 ±
    v·size_v/2; a disk is the ellipse inside it."""

    area_light: np.ndarray  # (L,) bool
    center: np.ndarray  # (L, 3)
    normal: np.ndarray  # (L, 3) the side it emits to
    axis_u: np.ndarray  # (L, 3)
    axis_v: np.ndarray  # (L, 3)
    size: np.ndarray  # (L, 2)
    disk: np.ndarray  # (L,) bool
    radiance: np.ndarray  # (L, 3) W/(m² sr)

    @classmethod
    def of(cls, lights: list) -> AreaTable:
        n = len(lights)
        z = np.zeros((n, 3))
        table = cls(np.zeros(n, bool), z.copy(), z.copy(), z.copy(), z.copy(),
                    np.zeros((n, 2)), np.zeros(n, bool), z.copy())
        for i, x in enumerate(lights):
            if isinstance(x, AreaLight):
                table.area_light[i] = True
                table.center[i] = x.center
                table.normal[i] = normalize(np.asarray(x.normal, float))
                table.axis_u[i], table.axis_v[i] = x.axis_u, x.axis_v
                table.size[i] = x.size_u, x.size_v
                table.disk[i] = x.shape == "DISK"
                table.radiance[i] = x.radiance
        return table

    def area(self, which: np.ndarray) -> np.ndarray:
        su, sv = self.size[which, 0], self.size[which, 1]
        return np.where(self.disk[which], 0.25 * np.pi, 1.0) * su * sv

    def points(self, which: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """(r, k, 3) points on lights ``which`` (r,) at ``uv`` (r, k, 2) in [0,1)²,
        uniform in area."""
        su, sv = self.size[which, 0][:, None], self.size[which, 1][:, None]
        x, y = uv[..., 0] - 0.5, uv[..., 1] - 0.5
        disk = np.flatnonzero(self.disk[which])
        if len(disk):  # (rectangles, the most, need no trigonometry)
            xy = 0.5 * uniform_disk(uv[disk])
            x[disk], y[disk] = xy[..., 0], xy[..., 1]
        x, y = x * su, y * sv
        return (self.center[which][:, None] + x[..., None] * self.axis_u[which][:, None]
                + y[..., None] * self.axis_v[which][:, None])

    @cached_property
    def _probes(self) -> np.ndarray:
        """(L, 5, 3) where ``unshadowed`` looks at each light from: its centre, then its
        corners."""
        half_u = 0.5 * self.size[:, 0:1] * self.axis_u
        half_v = 0.5 * self.size[:, 1:2] * self.axis_v
        return np.stack([self.center] + [self.center + su * half_u + sv * half_v
                                         for su in (-1, 1) for sv in (-1, 1)], axis=1)

    def unshadowed(self, which: np.ndarray, p: np.ndarray, n: np.ndarray,
                   coarse: bool = False) -> np.ndarray:
        """(r,) luminance of the irradiance lights ``which`` would give points ``p``
        unshadowed, from the centre and the corners (a light close by is not a point);
        ``coarse``: from the centre only (enough to pick one light by)."""
        d = self._probes[which, : 1 if coarse else 5] - p[:, None]  # (r, k, 3)
        area = self.size[which, 0] * self.size[which, 1]
        r2 = np.einsum("ikj,ikj->ik", d, d)
        r = np.maximum(np.sqrt(r2), 1e-30)
        cos_r = np.maximum(np.einsum("ikj,ij->ik", d, n) / r, 0)
        cos_l = np.maximum(-np.einsum("ikj,ij->ik", d, self.normal[which]) / r, 0)
        total = (cos_r * cos_l / np.maximum(r2, area[:, None])).sum(axis=1)
        return self._brightness[which] * area * total / d.shape[1]

    @cached_property
    def _brightness(self) -> np.ndarray:
        """(L,) luminance of each light's radiance."""
        return luminance(self.radiance)


def cone(cos_t: np.ndarray, cos_half: np.ndarray, smooth: np.ndarray) -> np.ndarray:
    """Cycles' spot cone at cosθ to its axis: smoothstep over (cosθ − cos½angle) /
    smooth, with smooth = (1 − cos½angle)·blend; a hard edge where smooth is 0."""
    x = np.clip((cos_t - cos_half) / np.maximum(smooth, 1e-30), 0.0, 1.0)
    soft = x * x * (3.0 - 2.0 * x)
    return np.where(smooth > 0, soft, (cos_t > cos_half).astype(soft.dtype))


def row_patterns(count: int, rng: np.random.Generator, strata: Strata | None,
                 salt: np.ndarray, npat: int, build) -> tuple[np.ndarray, np.ndarray]:
    """Stratified sets for rows of different lights: with ``strata``, one table for all
    lamps and each row's own pick of it by its light's ``salt`` (so a point keeps its
    pattern per lamp across passes); without, ``build(count, rng, n)`` and a random
    pick per row (n = ``pattern_count``: at least ``npat``)."""
    if strata is None:
        npat = pattern_count(len(salt), npat)
        return build(count, rng, npat), rng.integers(0, npat, len(salt))
    uv, _ = strata.patterns(count, npat, LAMP_SALT)
    return uv, (strata.key * (2 * salt + 3) + salt) % npat


LAMP_SALT = 1 << 20  # the table's salt: apart from the emitters', the gather's and others
