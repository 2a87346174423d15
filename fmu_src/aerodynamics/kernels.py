"""Numba kernels: every hot loop of the vortex lattice lives here.

Vortex segments are passed as structure-of-arrays (start point a, end point b,
strength, squared core radius) so that the inner loop over segments vectorises.
The induced velocity of a straight segment uses the Biot-Savart law with a
Kaufmann-Scully (Vatistas n = 1) core: the |r1 x r2|^2 denominator gets
(r_c |r0|)^2 added, which is branch-free and finite everywhere.
Compiled code is cached on disk (cache=True), so a second process does not
compile again.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

FOUR_PI_INV = 1.0 / (4.0 * np.pi)
# Keeps |r| and the core denominator finite for points on a segment or its ends
# (a segment induces nothing at its own end points or along its own line).
_TINY = 1e-24


@njit(parallel=True, fastmath=True, cache=True)
def induced_velocity(points, ax, ay, az, bx, by, bz, strength, core2):
    """Velocity induced at `points` (P, 3) by vortex segments a->b (SoA, length S)."""
    n_points = points.shape[0]
    n_segments = ax.shape[0]
    out = np.zeros((n_points, 3))
    for p in prange(n_points):
        px = points[p, 0]
        py = points[p, 1]
        pz = points[p, 2]
        u = 0.0
        v = 0.0
        w = 0.0
        for s in range(n_segments):
            r1x = px - ax[s]
            r1y = py - ay[s]
            r1z = pz - az[s]
            r2x = px - bx[s]
            r2y = py - by[s]
            r2z = pz - bz[s]
            r0x = bx[s] - ax[s]
            r0y = by[s] - ay[s]
            r0z = bz[s] - az[s]
            cx = r1y * r2z - r1z * r2y
            cy = r1z * r2x - r1x * r2z
            cz = r1x * r2y - r1y * r2x
            c2 = cx * cx + cy * cy + cz * cz
            r02 = r0x * r0x + r0y * r0y + r0z * r0z
            inv_r1 = 1.0 / np.sqrt(r1x * r1x + r1y * r1y + r1z * r1z + _TINY)
            inv_r2 = 1.0 / np.sqrt(r2x * r2x + r2y * r2y + r2z * r2z + _TINY)
            dot = (r0x * r1x + r0y * r1y + r0z * r1z) * inv_r1 - (r0x * r2x + r0y * r2y + r0z * r2z) * inv_r2
            k = strength[s] * dot / (c2 + core2[s] * r02 + _TINY)
            u += k * cx
            v += k * cy
            w += k * cz
        out[p, 0] = u * FOUR_PI_INV
        out[p, 1] = v * FOUR_PI_INV
        out[p, 2] = w * FOUR_PI_INV
    return out


@njit(fastmath=True, cache=True, inline="always")
def _segment_velocity(px, py, pz, ax, ay, az, bx, by, bz, core2):
    r1x = px - ax
    r1y = py - ay
    r1z = pz - az
    r2x = px - bx
    r2y = py - by
    r2z = pz - bz
    r0x = bx - ax
    r0y = by - ay
    r0z = bz - az
    cx = r1y * r2z - r1z * r2y
    cy = r1z * r2x - r1x * r2z
    cz = r1x * r2y - r1y * r2x
    c2 = cx * cx + cy * cy + cz * cz
    r02 = r0x * r0x + r0y * r0y + r0z * r0z
    inv_r1 = 1.0 / np.sqrt(r1x * r1x + r1y * r1y + r1z * r1z + _TINY)
    inv_r2 = 1.0 / np.sqrt(r2x * r2x + r2y * r2y + r2z * r2z + _TINY)
    dot = (r0x * r1x + r0y * r1y + r0z * r1z) * inv_r1 - (r0x * r2x + r0y * r2y + r0z * r2z) * inv_r2
    k = dot / (c2 + core2 * r02 + _TINY) * FOUR_PI_INV
    return k * cx, k * cy, k * cz


@njit(parallel=True, fastmath=True, cache=True)
def ring_normal_influence(points, normals, rings, core2):
    """AIC block: normal velocity at points (P, 3) along normals (P, 3) induced by
    unit-strength ring vortices `rings` (R, 4, 3), corners in circulation order."""
    n_points = points.shape[0]
    n_rings = rings.shape[0]
    out = np.empty((n_points, n_rings))
    for p in prange(n_points):
        px = points[p, 0]
        py = points[p, 1]
        pz = points[p, 2]
        nx = normals[p, 0]
        ny = normals[p, 1]
        nz = normals[p, 2]
        for r in range(n_rings):
            u = 0.0
            v = 0.0
            w = 0.0
            for leg in range(4):
                nxt = (leg + 1) % 4
                du, dv, dw = _segment_velocity(
                    px, py, pz,
                    rings[r, leg, 0], rings[r, leg, 1], rings[r, leg, 2],
                    rings[r, nxt, 0], rings[r, nxt, 1], rings[r, nxt, 2],
                    core2[r],
                )
                u += du
                v += dv
                w += dw
            out[p, r] = u * nx + v * ny + w * nz
    return out
