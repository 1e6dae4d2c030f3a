"""The per-pixel loops of :class:`~.projection.Panorama`, compiled with numba.

Fused loops replace chains of whole-array OpenCV calls, each of which makes one pass
over the box's memory (the blend is memory-bound: a 1920×960 canvas does not fit in the
caches): the frame padded into the RGBA source, the camera coordinates of a box of canvas
pixels, and the blend of a remapped box into the running sums with the display image
renormalised. The sampling itself stays :func:`cv2.remap`.

Importing this module raises ImportError when numba is missing; :mod:`.projection` then
uses the same steps as OpenCV calls (``Panorama(..., use_kernel=False)``);
``test_panorama`` holds the two paths equal.
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["fill_source", "camera_maps", "blend", "OUTSIDE"]

# error_model="numpy": no zero-division checks, which would keep the loops from vectorising.
_jit = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")

#: Camera coordinate given to canvas pixels behind the camera (outside any image).
OUTSIDE = -1.0e4


@_jit
def fill_source(frame, src):  # pragma: no cover - compiled
    """Copy an RGB frame ``h × w × 3`` into the colour channels of the padded RGBA
    source ``(h + 2) × (w + 2) × 4``, replicating the edge pixels into the one-pixel
    ring (whose alpha, the weight, is 0 and is not touched)."""
    h, w = frame.shape[0], frame.shape[1]
    for r in range(h + 2):
        fr = min(max(r - 1, 0), h - 1)
        row = frame[fr]
        out = src[r]
        for c in range(w + 2):
            fc = min(max(c - 1, 0), w - 1)
            out[c, 0] = row[fc, 0]
            out[c, 1] = row[fc, 1]
            out[c, 2] = row[fc, 2]


@_jit
def camera_maps(cos_phi, sin_phi, az, ax, ay, kz, kx, ky, z_min,
                map_x, map_y):  # pragma: no cover - compiled
    """Camera coordinates of a box of canvas pixels (see ``Panorama._add_box``).

    For row ``r`` and column ``c`` the depth is ``z = cos_phi[r] az[c] + sin_phi[r] kz``
    and the coordinates ``(cos_phi[r] ax[c] + sin_phi[r] kx) / z`` and the same with
    ``ay, ky``; pixels with ``z <= z_min`` (behind the camera) get :data:`OUTSIDE`.
    All float32 and branch-free, so that the inner loop vectorises.
    """
    h, w = map_x.shape
    out = np.float32(OUTSIDE)
    zm = np.float32(z_min)
    one = np.float32(1.0)
    for r in range(h):
        cp = cos_phi[r]
        bz = sin_phi[r] * np.float32(kz)
        bx = sin_phi[r] * np.float32(kx)
        by = sin_phi[r] * np.float32(ky)
        rx = map_x[r]
        ry = map_y[r]
        for c in range(w):
            z = cp * az[c] + bz
            ok = z > zm
            inv = one / (z if ok else one)
            x = (cp * ax[c] + bx) * inv
            y = (cp * ay[c] + by) * inv
            rx[c] = x if ok else out
            ry[c] = y if ok else out


@_jit
def blend(sample, acc, wsum, image, r0, c0):  # pragma: no cover - compiled
    """Blend a remapped RGBA box ``sample`` (``h × w × 4`` uint8, alpha = weight) into
    the canvas at rows ``r0 …``, columns ``c0 …``: the running sums ``acc += rgb · alpha``
    and ``wsum += alpha`` (float32, whole canvas) and the display ``image`` (uint8) set to
    ``acc / wsum`` rounded, only where alpha > 0. Returns the number of such pixels."""
    h, w = sample.shape[0], sample.shape[1]
    n = 0
    for i in range(h):
        s = sample[i]
        a = acc[r0 + i]
        ws = wsum[r0 + i]
        im = image[r0 + i]
        for j in range(w):
            al = s[j, 3]
            if al != 0:
                wt = np.float32(al)
                c = c0 + j
                total = ws[c] + wt
                ws[c] = total
                inv = np.float32(1.0) / total
                v0 = a[c, 0] + np.float32(s[j, 0]) * wt
                v1 = a[c, 1] + np.float32(s[j, 1]) * wt
                v2 = a[c, 2] + np.float32(s[j, 2]) * wt
                a[c, 0] = v0
                a[c, 1] = v1
                a[c, 2] = v2
                im[c, 0] = np.uint8(min(v0 * inv + np.float32(0.5), np.float32(255.0)))
                im[c, 1] = np.uint8(min(v1 * inv + np.float32(0.5), np.float32(255.0)))
                im[c, 2] = np.uint8(min(v2 * inv + np.float32(0.5), np.float32(255.0)))
                n += 1
    return n
