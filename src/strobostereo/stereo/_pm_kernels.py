"""Numba kernels of PatchMatch Stereo (Bleyer, Rhemann & Rother, BMVC 2011).

Notation follows the paper: a pixel p carries a plane f_p with ``d = a·x + b·y + c`` (PMS eq. 1);
its cost is m(p, f) = Σ_q w(p, q)·ρ(q, q − d_q) over a square window (eq. 2), with adaptive support
weights w = exp(−‖I_p − I_q‖₁/γ) (eq. 3) and the truncated colour + gradient dissimilarity
ρ = (1 − α)·min(‖I_q − I'_q'‖₁, τ_col) + α·min(|∇I_q − ∇I'_q'|, τ_grad) (eq. 5).

Both views are processed by the same kernels: the right view is matched as a left view of the
horizontally mirrored pair (mirrored right as reference, mirrored left as the other image), so every
view's pixel x matches the other image at x − d. Planes are stored per view in that view's own
(mirrored for the right) coordinates.

Spatial propagation runs in the paper's serial scan order (``sweep_scan``), parallelised as a
wavefront over anti-diagonals, which gives exactly the serial result; a red–black (checkerboard)
schedule (``sweep``; Galliani et al., "Gipuma", ICCV 2015, §3.2) is kept as an option. Random
numbers come from a counter-based hash of (seed, view, iteration, pixel), so runs are
deterministic given the seed and do not depend on the thread count.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

_U1 = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0


@njit(cache=True, inline="always")
def _mix(k):
    # splitmix64 finaliser
    k = (k ^ (k >> _S30)) * _M1
    k = (k ^ (k >> _S27)) * _M2
    return k ^ (k >> _S31)


@njit(cache=True, inline="always")
def _key(seed, view, it, y, x):
    k = np.uint64(seed) * _U1 + np.uint64(view * 1000003 + it)
    k = _mix(k) + np.uint64(y) * np.uint64(0x100000001B3) + np.uint64(x)
    return _mix(k)


@njit(cache=True, inline="always")
def _uniform(state):
    # returns (u in [0,1), new_state)
    state = state + _U1
    r = _mix(state)
    return float(r >> _S11) * _INV53, state


@njit(cache=True, fastmath=True)
def _weights(I0, lut, y, x, half, step, wbuf):
    """Adaptive support weights w(p, q) (PMS eq. 3) of the (sub-sampled) window of p, 0 outside."""
    H, W = I0.shape[0], I0.shape[1]
    k = 0
    r0, g0, b0 = I0[y, x, 0], I0[y, x, 1], I0[y, x, 2]
    nl = lut.shape[0] - 1
    for dy in range(-half, half + 1, step):
        qy = y + dy
        for dx in range(-half, half + 1, step):
            qx = x + dx
            if qy < 0 or qy >= H or qx < 0 or qx >= W:
                wbuf[k] = 0.0
            else:
                dc = abs(I0[qy, qx, 0] - r0) + abs(I0[qy, qx, 1] - g0) + abs(I0[qy, qx, 2] - b0)
                i = int(dc)
                if i > nl:
                    i = nl
                wbuf[k] = lut[i]
            k += 1


@njit(cache=True, fastmath=True)
def _plane_cost(I0, I1, wbuf, y, x, a, b, c, half, step, alpha, tau_c, tau_g, best):
    """m(p, f) of PMS eq. 2 with early termination once the partial sum exceeds ``best``.

    ``I1`` carries one padding column on the right (``W + 1``) so linear interpolation needs no
    branch; window samples outside ``I0`` have zero weight in ``wbuf``.
    """
    H, W = I0.shape[0], I0.shape[1]
    al = np.float32(alpha)
    ial = np.float32(1.0 - alpha)
    tc = np.float32(tau_c)
    tg = np.float32(tau_g)
    rho_max = ial * tc + al * tg
    wm1 = np.float32(W - 1)
    one = np.float32(1.0)
    cost = 0.0
    nx = (2 * half) // step + 1
    rc = half // step
    x_lo = x - half
    dd = np.float32(a * step)
    # rows from the centre outwards: the heaviest weights come first, so the early termination
    # against ``best`` triggers sooner (the sum itself is the same)
    for t in range(nx):
        off = (t + 1) // 2
        i = rc - off if t % 2 == 1 else rc + off
        k = i * nx
        qy = y + (i - rc) * step
        if qy < 0 or qy >= H:
            continue
        d = np.float32(a * x_lo + b * qy + c)  # plane disparity at the row's first sample (eq. 1)
        rs = np.float32(0.0)
        for j in range(nx):
            qx = x_lo + j * step
            w = wbuf[k + j]
            xm = np.float32(qx) - d
            d += dd
            if w == 0.0:
                continue
            if xm < 0.0 or xm > wm1:
                rs += w * rho_max
                continue
            x0 = int(xm)
            f = xm - np.float32(x0)
            g = one - f
            dc = (abs(I0[qy, qx, 0] - (g * I1[qy, x0, 0] + f * I1[qy, x0 + 1, 0]))
                  + abs(I0[qy, qx, 1] - (g * I1[qy, x0, 1] + f * I1[qy, x0 + 1, 1]))
                  + abs(I0[qy, qx, 2] - (g * I1[qy, x0, 2] + f * I1[qy, x0 + 1, 2])))
            dg = (abs(I0[qy, qx, 3] - (g * I1[qy, x0, 3] + f * I1[qy, x0 + 1, 3]))
                  + abs(I0[qy, qx, 4] - (g * I1[qy, x0, 4] + f * I1[qy, x0 + 1, 4])))
            rs += w * (ial * min(dc, tc) + al * min(dg, tg))  # eq. 5, truncated
        cost += rs
        if cost >= best:
            return cost
    return cost


@njit(cache=True, inline="always")
def _try_plane(I0, I1, wbuf, y, x, a, b, c, half, step, alpha, tau_c, tau_g, d_min, d_max, best, ba, bb, bc):
    """Candidate plane (a, b, c) for p: kept if its disparity at p is in range and its cost beats
    ``best``. Returns the (possibly new) best cost and plane."""
    z = a * x + b * y + c
    if z < d_min or z > d_max:
        return best, ba, bb, bc
    cc = _plane_cost(I0, I1, wbuf, y, x, a, b, c, half, step, alpha, tau_c, tau_g, best)
    if cc < best:
        return cc, a, b, c
    return best, ba, bb, bc


@njit(cache=True, inline="always")
def _to_other_view(a, b, c, W):
    """Plane of one view expressed in the other (mirrored) view: x_o = x − d, then x_o → W−1−x_o."""
    s = 1.0 - a
    if abs(s) < 1e-6:
        s = 1e-6
    return -a / s, b / s, (c + a * (W - 1.0)) / s


@njit(cache=True, parallel=True)
def init_planes(planes, H, W, d_min, d_max, seed, view, max_slant):
    """Random plane per pixel (PMS §2.1): disparity uniform in range, random unit normal."""
    for y in prange(H):
        for x in range(W):
            st = _key(seed, view, 9999, y, x)
            u, st = _uniform(st)
            z = d_min + u * (d_max - d_min)
            u1, st = _uniform(st)
            u2, st = _uniform(st)
            # normal with n_z >= cos(max_slant): uniform azimuth, slant below the limit
            phi = 2.0 * np.pi * u1
            cmin = np.cos(max_slant)
            nz = cmin + (1.0 - cmin) * u2
            sxy = np.sqrt(max(1.0 - nz * nz, 0.0))
            nxv, nyv = sxy * np.cos(phi), sxy * np.sin(phi)
            a = -nxv / nz
            b = -nyv / nz
            planes[y, x, 0] = a
            planes[y, x, 1] = b
            planes[y, x, 2] = z - a * x - b * y


@njit(cache=True, parallel=True)
def eval_costs(I0, I1, lut, planes, costs, half, step, alpha, tau_c, tau_g):
    H, W = I0.shape[0], I0.shape[1]
    nw = ((2 * half) // step + 1) ** 2
    for y in prange(H):
        wbuf = np.empty(nw, dtype=np.float32)
        for x in range(W):
            _weights(I0, lut, y, x, half, step, wbuf)
            costs[y, x] = _plane_cost(I0, I1, wbuf, y, x, planes[y, x, 0], planes[y, x, 1], planes[y, x, 2],
                                      half, step, alpha, tau_c, tau_g, np.inf)


@njit(cache=True)
def _update_pixel(I0, I1, lut, planes, costs, other_planes, y, x, offs, key_it, seed, view, half, step, alpha,
                  tau_c, tau_g, d_min, d_max, cmin, use_view, dz_min, dz_start, dn_start, wbuf):
    """Spatial propagation, view propagation and plane refinement of one pixel (PMS §2.2).

    ``offs`` (n, 2) holds the (dy, dx) of the neighbours whose planes are tested; they must not be
    written concurrently (the schedules below guarantee it).
    """
    H, W = I0.shape[0], I0.shape[1]
    _weights(I0, lut, y, x, half, step, wbuf)
    ba, bb, bc = planes[y, x, 0], planes[y, x, 1], planes[y, x, 2]
    best = costs[y, x]
    # --- spatial propagation (PMS §2.2)
    for k in range(offs.shape[0]):
        ny = y + offs[k, 0]
        nx = x + offs[k, 1]
        if nx < 0 or nx >= W or ny < 0 or ny >= H:
            continue
        a, b, c = planes[ny, nx, 0], planes[ny, nx, 1], planes[ny, nx, 2]
        if a == ba and b == bb and c == bc:
            continue  # converged neighbours often share p's plane: nothing to test
        best, ba, bb, bc = _try_plane(I0, I1, wbuf, y, x, a, b, c, half, step, alpha, tau_c, tau_g, d_min, d_max,
                                      best, ba, bb, bc)
    # --- view propagation (PMS §2.2): other-view pixels whose plane maps onto p
    if use_view:
        xt = W - 1 - x  # p's column in the other (mirrored) view's frame
        lo = xt + int(np.floor(d_min))
        hi = xt + int(np.ceil(d_max)) + 1
        if lo < 0:
            lo = 0
        if hi > W - 1:
            hi = W - 1
        for xu in range(lo, hi + 1):
            ua, ub, uc = other_planes[y, xu, 0], other_planes[y, xu, 1], other_planes[y, xu, 2]
            du = ua * xu + ub * y + uc
            if int(np.floor(xu - du + 0.5)) != xt:
                continue
            a, b, c = _to_other_view(ua, ub, uc, W)
            best, ba, bb, bc = _try_plane(I0, I1, wbuf, y, x, a, b, c, half, step, alpha, tau_c, tau_g, d_min,
                                          d_max, best, ba, bb, bc)
    # --- plane refinement (PMS §2.2): Δz from maxdisp/2, Δn from 1, both halved until Δz < dz_min
    st = _key(seed, view, key_it, y, x)
    dz = 0.5 * (d_max - d_min) if dz_start <= 0.0 else dz_start
    dn = 1.0 if dz_start <= 0.0 else dn_start
    while dz >= dz_min:
        z0 = ba * x + bb * y + bc
        nrm = np.sqrt(ba * ba + bb * bb + 1.0)
        nx0, ny0, nz0 = -ba / nrm, -bb / nrm, 1.0 / nrm
        u, st = _uniform(st)
        z = z0 + (2.0 * u - 1.0) * dz
        u, st = _uniform(st)
        nxv = nx0 + (2.0 * u - 1.0) * dn
        u, st = _uniform(st)
        nyv = ny0 + (2.0 * u - 1.0) * dn
        u, st = _uniform(st)
        nzv = nz0 + (2.0 * u - 1.0) * dn
        dz *= 0.5
        dn *= 0.5
        nn = np.sqrt(nxv * nxv + nyv * nyv + nzv * nzv)
        if nn < 1e-9 or z < d_min or z > d_max:
            continue
        nzv /= nn
        if nzv < cmin:
            continue
        a = -(nxv / nn) / nzv
        b = -(nyv / nn) / nzv
        c = z - a * x - b * y
        cc = _plane_cost(I0, I1, wbuf, y, x, a, b, c, half, step, alpha, tau_c, tau_g, best)
        if cc < best:
            best, ba, bb, bc = cc, a, b, c
    planes[y, x, 0] = ba
    planes[y, x, 1] = bb
    planes[y, x, 2] = bc
    costs[y, x] = best


@njit(cache=True, parallel=True)
def sweep_scan(I0, I1, lut, planes, costs, other_planes, it, seed, view, half, step, alpha, tau_c, tau_g,
               d_min, d_max, max_slant, use_view, dz_min, dz_start, dn_start):
    """One PMS iteration of one view in the paper's serial scan order (PMS §2.2).

    Even ``it``: top-left to bottom-right, testing the left and upper neighbours; odd ``it``:
    bottom-right to top-left with the right and lower ones. A pixel then sees its neighbours'
    planes *of this sweep*, so a good plane can travel across the whole image in one iteration.
    The serial scan is run as a wavefront: the pixels of one anti-diagonal x + y = k depend only
    on diagonal k ∓ 1, so each diagonal runs in parallel and the result equals the serial scan
    (and does not depend on the thread count).
    """
    H, W = I0.shape[0], I0.shape[1]
    nw = ((2 * half) // step + 1) ** 2
    cmin = np.cos(max_slant)
    fwd = it % 2 == 0
    offs = np.empty((2, 2), np.int64)
    sgn = -1 if fwd else 1
    offs[0, 0], offs[0, 1] = 0, sgn
    offs[1, 0], offs[1, 1] = sgn, 0
    bufs = np.empty((H, nw), np.float32)  # one per row: a diagonal holds each row at most once
    for kk in range(H + W - 1):
        k = kk if fwd else H + W - 2 - kk
        y0 = max(0, k - (W - 1))
        y1 = min(H - 1, k)
        for y in prange(y0, y1 + 1):
            wbuf = bufs[y]
            _update_pixel(I0, I1, lut, planes, costs, other_planes, y, k - y, offs, 2 * it, seed, view, half,
                          step, alpha, tau_c, tau_g, d_min, d_max, cmin, use_view, dz_min, dz_start, dn_start,
                          wbuf)


@njit(cache=True, parallel=True)
def sweep(I0, I1, lut, planes, costs, other_planes, colour, it, seed, view, half, step, alpha, tau_c, tau_g,
          d_min, d_max, max_slant, use_view, dz_min, dists, dz_start, dn_start):
    """One red–black half-sweep: spatial propagation, view propagation and plane refinement.

    Pixels with ``(x + y) % 2 == colour`` are updated; their neighbours (the other colour) are
    read only, so rows run in parallel. Candidates: the 4 neighbours at each (odd) distance of
    ``dists`` (Gipuma's sparse red–black pattern is 1 and 5), the other view's planes that land
    on p (PMS view propagation), then PMS §2.2 plane refinement with search intervals halving
    from Δz = (d_max − d_min)/2, Δn = 1 down to Δz < ``dz_min``.
    ``dz_start`` > 0 (with ``dn_start``) and an empty ``dists`` make it a local polish: refinement
    only, from a small interval, so no plane jumps to another surface.
    """
    H, W = I0.shape[0], I0.shape[1]
    nw = ((2 * half) // step + 1) ** 2
    cmin = np.cos(max_slant)
    offs = np.empty((4 * dists.shape[0], 2), np.int64)
    for k in range(offs.shape[0]):
        dist = dists[k // 4]
        j = k % 4
        offs[k, 0] = 0 if j < 2 else (-dist if j == 2 else dist)
        offs[k, 1] = (-dist if j == 0 else dist) if j < 2 else 0
    for y in prange(H):
        wbuf = np.empty(nw, dtype=np.float32)
        x_start = (colour + y) % 2
        for x in range(x_start, W, 2):
            _update_pixel(I0, I1, lut, planes, costs, other_planes, y, x, offs, it * 2 + colour, seed, view,
                          half, step, alpha, tau_c, tau_g, d_min, d_max, cmin, use_view, dz_min, dz_start,
                          dn_start, wbuf)


@njit(cache=True, parallel=True)
def plane_disparity(planes, out):
    H, W = planes.shape[0], planes.shape[1]
    for y in prange(H):
        for x in range(W):
            out[y, x] = planes[y, x, 0] * x + planes[y, x, 1] * y + planes[y, x, 2]


@njit(cache=True, parallel=True)
def lr_check(d0, d1, tol, valid, lr_diff):
    """PMS §2.3 left–right consistency: |d_L(p) − d_R(p − d_L(p))| ≤ tol (d1 is mirrored)."""
    H, W = d0.shape
    for y in prange(H):
        for x in range(W):
            xr = int(np.floor(x - d0[y, x] + 0.5))
            if xr < 0 or xr >= W:
                valid[y, x] = False
                lr_diff[y, x] = np.inf
                continue
            e = abs(d0[y, x] - d1[y, W - 1 - xr])
            lr_diff[y, x] = e
            valid[y, x] = e <= tol


@njit(cache=True, parallel=True)
def fill_background(planes, valid, out):
    """PMS §2.3 filling: an invalid pixel takes the lower disparity of the planes of its nearest
    valid left and right neighbours, extrapolated to it (occlusions are background)."""
    H, W = valid.shape
    for y in prange(H):
        for x in range(W):
            if valid[y, x]:
                continue
            best = np.inf
            for xl in range(x - 1, -1, -1):
                if valid[y, xl]:
                    best = planes[y, xl, 0] * x + planes[y, xl, 1] * y + planes[y, xl, 2]
                    break
            for xr in range(x + 1, W):
                if valid[y, xr]:
                    v = planes[y, xr, 0] * x + planes[y, xr, 1] * y + planes[y, xr, 2]
                    if v < best:
                        best = v
                    break
            out[y, x] = best  # inf when the row has no valid pixel


@njit(cache=True, parallel=True)
def weighted_median(I0, lut, disp, valid, half, step, out):
    """PMS §2.3: weighted median (adaptive support weights, eq. 3) of the filled pixels' window."""
    H, W = disp.shape
    nw = ((2 * half) // step + 1) ** 2
    for y in prange(H):
        wbuf = np.empty(nw, dtype=np.float32)
        vals = np.empty(nw, dtype=np.float64)
        ws = np.empty(nw, dtype=np.float64)
        for x in range(W):
            if valid[y, x]:
                out[y, x] = disp[y, x]
                continue
            _weights(I0, lut, y, x, half, step, wbuf)
            n = 0
            tot = 0.0
            k = 0
            for dy in range(-half, half + 1, step):
                for dx in range(-half, half + 1, step):
                    w = wbuf[k]
                    k += 1
                    if w == 0.0:
                        continue
                    v = disp[y + dy, x + dx]
                    if not np.isfinite(v):
                        continue
                    vals[n] = v
                    ws[n] = w
                    tot += w
                    n += 1
            if n == 0:
                out[y, x] = disp[y, x]
                continue
            order = np.argsort(vals[:n])
            acc = 0.0
            m = vals[order[n - 1]]
            for i in range(n):
                acc += ws[order[i]]
                if acc >= 0.5 * tot:
                    m = vals[order[i]]
                    break
            out[y, x] = m


@njit(cache=True, parallel=True)
def weight_sums(I0, lut, half, step, out):
    """Σ_q w(p, q) over each pixel's window: the cost of a window mismatched everywhere is this × ρ_max."""
    H, W = I0.shape[0], I0.shape[1]
    nw = ((2 * half) // step + 1) ** 2
    for y in prange(H):
        wbuf = np.empty(nw, dtype=np.float32)
        for x in range(W):
            _weights(I0, lut, y, x, half, step, wbuf)
            s = 0.0
            for k in range(nw):
                s += wbuf[k]
            out[y, x] = s
