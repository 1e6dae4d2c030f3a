"""The per-pixel loops of :class:`~.projection.Panorama`, compiled with numba.

Fused loops replace chains of whole-array OpenCV calls (each a pass over the box's
memory) or of small numpy calls (each a few microseconds of overhead): the frame padded
into the RGBA source, the camera coordinates of a box of canvas pixels, the blend of a
remapped box into the running sums with the display image renormalised, and the footprint
boxes. The sampling itself stays :func:`cv2.remap`.

Importing this module raises ImportError when numba is missing; :mod:`.projection` then
uses the same steps as OpenCV calls (``Panorama(..., use_kernel=False)``);
``test_panorama`` holds the two paths equal.
"""
from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["fill_source", "camera_maps", "blend", "footprint_boxes", "OUTSIDE"]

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


@_jit
def _unwrapped_longitude(d, lam):  # pragma: no cover - compiled
    """Longitude (rad) along the closed outline ``d`` into ``lam`` (n + 1: the first
    point again at the end), unwrapped; returns its total winding."""
    n = d.shape[0]
    pi = np.pi
    two_pi = 2.0 * np.pi
    prev = math.atan2(d[0, 1], d[0, 0])
    lam[0] = prev
    acc = prev
    for i in range(1, n + 1):
        k = i % n
        raw = math.atan2(d[k, 1], d[k, 0])
        step = (raw - prev + pi) % two_pi - pi
        acc += step
        lam[i] = acc
        prev = raw
    return lam[n] - lam[0]


@_jit
def _strip_rows(d, lam, width, height, margin, strip, lo, hi, used):  # pragma: no cover
    """Per ``strip``-column strip, the row range ``lo..hi`` of the outline segments over
    it (their column ranges wrapped across the ±180° seam) and whether any is."""
    n = d.shape[0]
    n_strips = lo.shape[0]
    pi = np.pi
    su = width / (2.0 * np.pi)
    sv = height / pi
    for i in range(n):
        j = (i + 1) % n
        ua = (pi - lam[i]) * su - 0.5
        ub = (pi - lam[i + 1]) * su - 0.5
        va = (0.5 * pi - math.asin(min(1.0, max(-1.0, d[i, 2])))) * sv - 0.5
        vb = (0.5 * pi - math.asin(min(1.0, max(-1.0, d[j, 2])))) * sv - 0.5
        c0 = int(math.floor(min(ua, ub))) - margin
        c1 = int(math.ceil(max(ua, ub))) + margin
        r0 = int(math.floor(min(va, vb))) - margin
        r1 = int(math.ceil(max(va, vb))) + margin
        if c1 - c0 + 1 >= width:
            s_a, s_b, s_c, s_d = 0, n_strips - 1, 1, 0   # all strips, no second range
        else:
            a0 = c0 % width
            a1 = a0 + (c1 - c0)
            if a1 < width:
                s_a, s_b, s_c, s_d = a0 // strip, a1 // strip, 1, 0
            else:
                s_a, s_b, s_c, s_d = a0 // strip, n_strips - 1, 0, (a1 - width) // strip
        for s in range(s_a, s_b + 1):
            lo[s] = min(lo[s], r0)
            hi[s] = max(hi[s], r1)
            used[s] = True
        for s in range(s_c, s_d + 1):
            lo[s] = min(lo[s], r0)
            hi[s] = max(hi[s], r1)
            used[s] = True


@_jit
def _merge_strips(width, height, strip, box_cost, north, south, lo, hi, used,
                  out):  # pragma: no cover - compiled
    """The greedy merge of the used strips, left to right (a pole in view extends every
    strip to the top or bottom row); writes the boxes into ``out``, returns how many."""
    count = 0
    have = False
    b_c0 = b_c1 = b_r0 = b_r1 = b_own = 0
    for s in range(lo.shape[0]):
        if north:
            lo[s] = 0
            used[s] = True
        if south:
            hi[s] = height - 1
            used[s] = True
        if not used[s]:
            continue
        r_lo = min(max(lo[s], 0), height - 1)
        r_hi = min(max(hi[s], 0), height - 1)
        a = s * strip
        b = min(a + strip, width) - 1
        own = (b - a + 1) * (r_hi - r_lo + 1)
        if have and b_c1 + 1 == a:
            m_lo = min(b_r0, r_lo)
            m_hi = max(b_r1, r_hi)
            if (b - b_c0 + 1) * (m_hi - m_lo + 1) <= b_own + own + box_cost:
                b_c1, b_r0, b_r1, b_own = b, m_lo, m_hi, b_own + own
                continue
        if have:
            out[count, 0] = b_r0
            out[count, 1] = b_r1 + 1
            out[count, 2] = b_c0
            out[count, 3] = b_c1 + 1
            count += 1
        have = True
        b_c0, b_c1, b_r0, b_r1, b_own = a, b, r_lo, r_hi, own
    if have:
        out[count, 0] = b_r0
        out[count, 1] = b_r1 + 1
        out[count, 2] = b_c0
        out[count, 3] = b_c1 + 1
        count += 1
    return count


@_jit
def footprint_boxes(d, width, height, margin, strip, box_cost, north, south, axis_up,
                    out):  # pragma: no cover - compiled
    """The footprint boxes of :func:`.projection.footprint` from the outline rays ``d``
    (``N × 3``, world frame, in loop order), the same steps as its numpy version: unwrap
    the longitude along the closed loop (a loop winding by ±2π around a pole the pole
    tests missed takes the pole on the optical axis' side, ``axis_up``), per
    ``strip``-column strip the row range of the outline segments over it (full height
    from a pole in view), then the greedy merge. Writes ``(row0, row1, col0, col1)``
    (ends exclusive) into ``out`` and returns how many."""
    lam = np.empty(d.shape[0] + 1)
    if abs(_unwrapped_longitude(d, lam)) > np.pi and not (north or south):
        if axis_up:
            north = True
        else:
            south = True
    n_strips = (width + strip - 1) // strip
    lo = np.full(n_strips, height, np.int64)
    hi = np.full(n_strips, -1, np.int64)
    used = np.zeros(n_strips, np.bool_)
    _strip_rows(d, lam, width, height, margin, strip, lo, hi, used)
    return _merge_strips(width, height, strip, box_cost, north, south, lo, hi, used, out)
