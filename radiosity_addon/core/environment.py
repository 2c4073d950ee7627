"""Environment light: an equirectangular radiance map around the scene (Blender's
Environment Texture on the world), in W·sr⁻¹·m⁻².

Mapping (Cycles' ``direction_to_equirectangular``): a direction d in the map's frame
lands at u = 0.5 − atan2(d_y, d_x) / 2π, v = 1 − acos(d_z) / π, with pixel rows stored
bottom-up as Blender does (row 0 is the nadir, v = 0). Lookups take the nearest pixel.

A sun in a map is a few pixels thousands of times brighter than the rest: cosine-gather
rays find it too rarely, and the bake turns to speckle. ``split_suns`` takes such compact
bright spots out as sun lights (exact shadow rays, no noise) and leaves the remainder,
which is smooth enough to gather.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import luminance
from .scene import SunLight

SUN_CONTRAST = 20.0  # brighter than this × the map's mean luminance: a sun candidate
SUN_RADIUS = np.radians(10.0)  # a sun is at most this wide (a wider light: several)
SPOT_GAP_PIXELS = 3.0  # candidates further out than this past the last: another spot
MAX_SUNS = 16


@dataclass
class EnvironmentMap:
    """``radiance`` (H, W, 3) float32; ``rotation`` (3, 3) takes a world direction into
    the map's frame (d_map = rotation @ d_world)."""

    radiance: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        self.radiance = np.ascontiguousarray(self.radiance, dtype=np.float32)
        self.rotation = np.asarray(self.rotation, dtype=np.float64)
        if self.radiance.ndim != 3 or self.radiance.shape[2] != 3 or 0 in self.radiance.shape:
            raise ValueError(f"environment radiance must be (H, W, 3), got {self.radiance.shape}")
        if self.rotation.shape != (3, 3):
            raise ValueError("environment rotation must be 3×3")
        self._identity = bool(np.array_equal(self.rotation, np.eye(3)))

    def is_rotation(self) -> bool:
        """Whether ``rotation`` is finite and orthonormal (lookups and directions assume it)."""
        r = self.rotation
        return bool(np.isfinite(r).all() and np.allclose(r @ r.T, np.eye(3), atol=1e-6))

    def lookup(self, dirs: np.ndarray) -> np.ndarray:
        """(N, 3) float32 radiance seen along world directions ``dirs`` (N, 3), unit."""
        return np.take(self.radiance.reshape(-1, 3), self.pixel_index(dirs), axis=0)

    def pixel_index(self, dirs: np.ndarray) -> np.ndarray:
        """(N,) flat index (row · W + column) of the pixel each world direction hits."""
        h, w, _ = self.radiance.shape
        d = np.asarray(dirs, np.float32)
        if not self._identity:  # einsum, not `@`: no BLAS threads (see geometry.luminance)
            d = np.einsum("nj,kj->nk", d, self.rotation.astype(np.float32))
        u = 0.5 - np.arctan2(d[:, 1], d[:, 0]) * np.float32(0.5 / np.pi)
        v = 1.0 - np.arccos(np.clip(d[:, 2], -1.0, 1.0)) * np.float32(1.0 / np.pi)
        col = np.minimum((u * w).astype(np.int64), w - 1)
        row = np.minimum((v * h).astype(np.int64), h - 1)
        return row * w + col

    def directions(self) -> np.ndarray:
        """(H, W, 3) world direction of every pixel's centre."""
        h, w, _ = self.radiance.shape
        rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
        return self.directions_of(rows, cols)

    def directions_of(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(..., 3) world direction of the centres of pixels (rows, cols)."""
        h, w, _ = self.radiance.shape
        phi = np.pi - 2.0 * np.pi * (np.asarray(cols) + 0.5) / w  # the mapping's inverse
        theta = np.pi * (1.0 - (np.asarray(rows) + 0.5) / h)
        st = np.sin(theta)
        d = np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)
        return d @ self.rotation  # map frame -> world (rotation is orthonormal)

    def solid_angles(self) -> np.ndarray:
        """(H,) solid angle of one pixel in each row (sr); they sum to 4π over the map."""
        h, w, _ = self.radiance.shape
        z = np.cos(np.pi * (1.0 - np.arange(h + 1) / h))  # cos θ at the row edges
        return (z[1:] - z[:-1]) * (2.0 * np.pi / w)

    def mean(self) -> np.ndarray:
        """(3,) radiance averaged over the sphere by solid angle (not by pixel)."""
        om = self.solid_angles()
        return (self.radiance.astype(np.float64) * om[:, None, None]).sum(axis=(0, 1)) / (
            4.0 * np.pi
        )


def find_spots(env: EnvironmentMap, max_spots: int = MAX_SUNS) -> list[np.ndarray]:
    """Flat pixel indices of each bright spot of ``env`` (see split_suns), brightest first.

    Candidates are pixels brighter than ``SUN_CONTRAST`` × the map's mean luminance (so
    they cover at most 1/20 of the sphere). From the brightest one, a spot takes the
    candidates in order of their angle to it, up to ``SUN_RADIUS`` or to the first gap of
    a few pixels (a second spot beside it is a spot of its own); a wider bright region (a
    softbox, a bright haze) is covered by several spots, up to ``max_spots``."""
    lum = luminance(env.radiance).reshape(-1)
    threshold = spot_threshold(env)
    cand = np.flatnonzero(lum > threshold) if threshold > 0 else np.zeros(0, np.int64)
    h, w, _ = env.radiance.shape
    dirs = env.directions_of(cand // w, cand % w)  # only the candidates': maps are big
    clum = lum[cand].astype(np.float64)
    gap = SPOT_GAP_PIXELS * np.pi / h  # further apart than this: not one spot
    free = np.ones(len(cand), bool)
    spots = []
    while free.any() and len(spots) < max_spots:
        peak = int(np.argmax(np.where(free, clum, -1.0)))
        idx = np.flatnonzero(free)
        ang = np.arccos(np.clip(dirs[idx] @ dirs[peak], -1.0, 1.0))
        order = np.argsort(ang, kind="stable")
        near = ang[order] <= SUN_RADIUS
        steps = np.flatnonzero((np.diff(ang[order]) > gap) | ~near[1:])
        spot = idx[order[: steps[0] + 1 if len(steps) else len(order)]]
        free[spot] = False
        spots.append(cand[spot])
    return spots


def spot_threshold(env: EnvironmentMap) -> float:
    """Luminance above which a pixel may belong to a sun."""
    return SUN_CONTRAST * float(luminance(env.mean()))


def sun_of(dirs: np.ndarray, radiance: np.ndarray, omega: np.ndarray, pixel: float) -> SunLight:
    """The sun lamp holding the light Σ L·Ω of directions ``dirs`` (K, 3) with radiance
    (K, 3) and solid angles (K,): its direction the L·Ω-weighted mean, its angle that of
    the disc whose light spreads as far from that axis as theirs does (a disc of radius a
    has mean θ² = a²/2; ``pixel``, the angular size of one, adds its own spread), so a
    bright core in a faint glow casts the core's sharp shadow, not the glow's."""
    rad = np.asarray(radiance, np.float64)
    irradiance = (rad * omega[:, None]).sum(axis=0)  # RGB, at normal incidence
    weight = luminance(rad) * omega
    axis = (dirs * weight[:, None]).sum(axis=0)
    axis /= max(np.linalg.norm(axis), 1e-30)
    theta = np.arccos(np.clip(dirs @ axis, -1.0, 1.0))
    m2 = float((weight * theta**2).sum() / max(weight.sum(), 1e-300))
    angle = 2.0 * np.sqrt(2.0 * (m2 + pixel**2 / 6))
    return SunLight(direction=axis, irradiance=irradiance, angle=float(angle))


def split_suns(
    env: EnvironmentMap, max_suns: int = MAX_SUNS
) -> tuple[EnvironmentMap, list[SunLight]]:
    """Take the bright parts of ``env`` (find_spots) out as sun lights.

    A sun's pixels hand all their light to it and go black in the map, so the map and
    the suns together hold the map's light exactly. (Keeping the threshold's radiance in
    them left a wide softbox's pixels part of their light for the gather, and speckle.) What stays
    is at most 20× the mean: smooth enough for the cosine gather."""
    spots = find_spots(env, max_suns)
    if not spots:
        return env, []
    h, w, _ = env.radiance.shape
    flat = env.radiance.reshape(-1, 3)
    om = env.solid_angles()
    residual = env.radiance.copy()
    suns = []
    for px in spots:
        dirs = env.directions_of(px // w, px % w)
        suns.append(sun_of(dirs, flat[px], om[px // w], np.pi / h))
        residual.reshape(-1, 3)[px] = 0.0  # the sun takes all of it
    return EnvironmentMap(residual, env.rotation), suns
