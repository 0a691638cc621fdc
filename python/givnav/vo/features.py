"""ORB features and descriptor matching (OpenCV ORB; numpy Hamming distances).

Features are spread over the image on a grid, as ORB-SLAM2's extractor does, so the pose is
constrained everywhere rather than by the one textured corner. Two matchers:
``match_projected`` (guided: each projected map point looks only at features within a radius
of where it should be, as ORB-SLAM2's SearchByProjection) and ``match_bruteforce`` (ratio and
cross check, for relocalisation where no pose prediction exists).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from givnav import _core
from givnav.vo.camera import Camera

_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamming distance of (N, 32) uint8 descriptors (broadcasting allowed)."""
    a, b = np.broadcast_arrays(np.ascontiguousarray(a), np.ascontiguousarray(b))
    if _HAS_BITCOUNT and a.shape[-1] == 32:
        x = np.bitwise_xor(np.ascontiguousarray(a).view(np.uint64), np.ascontiguousarray(b).view(np.uint64))
        return np.bitwise_count(x).sum(axis=-1, dtype=np.int32)
    return _POPCOUNT[np.bitwise_xor(a, b)].sum(axis=-1, dtype=np.int32)


_HAS_BITCOUNT = hasattr(np, "bitwise_count")


@dataclass
class Features:
    kp_uv: np.ndarray  # (N,2) detected (distorted) pixel coordinates
    uv: np.ndarray  # (N,2) undistorted pixel coordinates
    octave: np.ndarray  # (N,) pyramid level
    desc: np.ndarray  # (N,32) uint8

    def __len__(self) -> int:
        return len(self.uv)


class OrbExtractor:
    """ORB with grid distribution: over-detect, then keep the strongest corners of each cell so
    every cell gets its share, topping up with the strongest leftovers."""

    def __init__(self, camera: Camera, n_features: int = 1000, scale_factor: float = 1.2, n_levels: int = 8,
                 grid: tuple = (8, 6), fast_threshold: int = 20, pyramid_correction: bool = False):
        self.camera = camera
        #: report each keypoint where its pyramid level's pixel is in the image (`true_position`)
        self.pyramid_correction = pyramid_correction
        self.n = n_features
        self.scale_factor = scale_factor
        self.grid = grid
        self.orb = cv2.ORB_create(nfeatures=2 * n_features, scaleFactor=scale_factor, nlevels=n_levels,
                                  edgeThreshold=19, patchSize=31, fastThreshold=fast_threshold)
        self.inv_sigma2 = 1.0 / scale_factor ** (2 * np.arange(n_levels))
        self.n_levels = n_levels
        self._maps: dict = {}

    def pyramid_maps(self, shape: tuple) -> np.ndarray:
        """(n_levels, 2, 2) [level, (gain, offset), (u, v)]: OpenCV's ORB reports a keypoint found
        at pixel x_L of pyramid level L as x_L s^L, but each level is resized from the one below
        to round(size / s^L) pixels with pixel centres aligned (INTER_LINEAR), so x_L sits at
        gain x_L + offset of the image; reported and true differ by up to 1.5 px at the image
        centre and more at its edges, different at every level -- a systematic error in the
        geometry every feature feeds (on rendered frames it shrinks the VO's scale by 0.1-0.3 %).
        The sizes follow OpenCV's ORB (each level round(size / s^L), resized from the level
        below); `tests/test_vo.py` checks the result against OpenCV itself by mirror symmetry."""
        key = tuple(shape[:2])
        if key not in self._maps:
            h, w = key
            out = np.zeros((self.n_levels, 2, 2))
            for axis, n in enumerate((w, h)):
                sizes = [n]
                for level in range(1, self.n_levels):
                    # OpenCV: float scale = pow(scaleFactor, level); Size(cvRound(n * (1.f / scale)))
                    inv = np.float32(1.0) / np.float32(self.scale_factor ** level)
                    sizes.append(int(np.rint(np.float32(n) * inv)))
                for level in range(self.n_levels):
                    gain, offset = 1.0, 0.0
                    for lv in range(level, 0, -1):  # x_{l-1} = (x_l + 0.5) n_{l-1} / n_l - 0.5
                        r = sizes[lv - 1] / sizes[lv]
                        gain, offset = gain * r, offset * r + 0.5 * r - 0.5
                    out[level, 0, axis], out[level, 1, axis] = gain, offset
            self._maps[key] = out
        return self._maps[key]

    def true_position(self, reported_uv: np.ndarray, octave: np.ndarray, shape: tuple) -> np.ndarray:
        """Image pixel (N,2) of keypoints OpenCV reported at `reported_uv` on pyramid levels `octave`."""
        maps = self.pyramid_maps(shape)[np.clip(octave, 0, self.n_levels - 1)]
        level_uv = reported_uv / (self.scale_factor ** octave.astype(np.float64))[:, None]
        return maps[:, 0] * level_uv + maps[:, 1]

    def __call__(self, gray: np.ndarray) -> Features:
        kps = self.orb.detect(gray, None)
        if len(kps) > self.n:
            kps = self._distribute(kps, gray.shape)
        kps, desc = self.orb.compute(gray, kps)
        if desc is None or len(kps) == 0:
            e = np.zeros((0, 2))
            return Features(e, e, np.zeros(0, int), np.zeros((0, 32), np.uint8))
        octave = np.array([k.octave for k in kps], dtype=np.int64)
        kp_uv = np.array([k.pt for k in kps], dtype=np.float64)
        if self.pyramid_correction:
            kp_uv = self.true_position(kp_uv, octave, gray.shape)
        return Features(kp_uv, self.camera.undistort(kp_uv), octave, desc)

    def _distribute(self, kps, shape):
        h, w = shape
        pts = np.array([k.pt for k in kps])
        resp = np.array([k.response for k in kps])
        gx, gy = self.grid
        cell = np.minimum((pts[:, 0] * gx / w).astype(int), gx - 1) + gx * np.minimum((pts[:, 1] * gy / h).astype(int), gy - 1)
        order = np.lexsort((-resp, cell))  # by cell, strongest first
        sc = cell[order]
        first = np.searchsorted(sc, sc, side="left")
        rank = np.arange(len(sc)) - first
        quota = self.n // (gx * gy)
        keep = np.zeros(len(kps), bool)
        keep[order[rank < quota]] = True
        left = self.n - keep.sum()
        if left > 0:
            rest = np.flatnonzero(~keep)
            keep[rest[np.argsort(-resp[rest])[:left]]] = True
        return [kps[i] for i in np.flatnonzero(keep)]


def match_projected(proj_uv: np.ndarray, map_desc: np.ndarray, feats: Features, radius_px: float,
                    max_hamming: int = 50, ratio: float = 0.9):
    """For each projected map point (M,2) find the best feature within ``radius_px``.
    Returns (map_idx, feat_idx, distance), one-to-one (a feature keeps its best map point).
    The Rust matcher (grid buckets, u64 popcounts); `match_projected_numpy` is its reference."""
    if len(proj_uv) == 0 or len(feats) == 0:
        z = np.zeros(0, int)
        return z, z, z
    return _core.match_projected(np.ascontiguousarray(proj_uv, dtype=np.float64), np.ascontiguousarray(map_desc, dtype=np.uint8),
                                 np.ascontiguousarray(feats.uv, dtype=np.float64), np.ascontiguousarray(feats.desc, dtype=np.uint8),
                                 float(radius_px), int(max_hamming), float(ratio))


def match_projected_numpy(proj_uv: np.ndarray, map_desc: np.ndarray, feats: Features, radius_px: float,
                          max_hamming: int = 50, ratio: float = 0.9, cell_px: float | None = None):
    """The same matching in vectorised numpy (the reference the Rust matcher is tested against)."""
    m, n = len(proj_uv), len(feats)
    if m == 0 or n == 0:
        z = np.zeros(0, int)
        return z, z, z
    cell = cell_px or max(radius_px, 8.0)
    fu = feats.uv
    cx = np.floor(fu[:, 0] / cell).astype(np.int64)
    cy = np.floor(fu[:, 1] / cell).astype(np.int64)
    x0, y0 = cx.min() - 1, cy.min() - 1
    nx = cx.max() - x0 + 2
    ny = cy.max() - y0 + 2
    cid = (cy - y0) * nx + (cx - x0)
    order = np.argsort(cid, kind="stable")  # features grouped by cell (CSR)
    start = np.zeros(nx * ny + 1, np.int64)
    np.cumsum(np.bincount(cid, minlength=nx * ny), out=start[1:])
    # the 3x3 block of cells around each projection covers the radius (cell >= radius)
    pcx = np.floor(proj_uv[:, 0] / cell).astype(np.int64) - x0
    pcy = np.floor(proj_uv[:, 1] / cell).astype(np.int64) - y0
    ok = (pcx >= 1) & (pcx < nx - 1) & (pcy >= 1) & (pcy < ny - 1)
    idx_m = np.flatnonzero(ok)
    if idx_m.size == 0:
        z = np.zeros(0, int)
        return z, z, z
    off = np.array([dy * nx + dx for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    cells = ((pcy[idx_m] * nx + pcx[idx_m])[:, None] + off[None, :]).ravel()
    lo, cnt = start[cells], start[cells + 1] - start[cells]
    total = int(cnt.sum())
    if total == 0:
        z = np.zeros(0, int)
        return z, z, z
    # expand every (map point, cell) into its features without a Python loop
    rep_r = np.repeat(np.arange(len(cells)) // 9, cnt)
    first_pos = np.cumsum(cnt) - cnt
    f = order[np.repeat(lo - first_pos, cnt) + np.arange(total)]
    d2 = np.sum((fu[f] - proj_uv[idx_m[rep_r]]) ** 2, axis=1)
    near = d2 <= radius_px * radius_px
    r, f = rep_r[near], f[near]  # candidate pairs, grouped by map point
    if r.size == 0:
        z = np.zeros(0, int)
        return z, z, z
    dist = hamming(feats.desc[f], map_desc[idx_m[r]])
    order = np.lexsort((dist, r))
    r, f, dist = r[order], f[order], dist[order]
    first = np.ones(len(r), bool)
    first[1:] = r[1:] != r[:-1]
    i1 = np.flatnonzero(first)
    has2 = np.zeros(len(i1), bool)
    nxt = i1 + 1
    has2[nxt < len(r)] = ~first[nxt[nxt < len(r)]]
    d1 = dist[i1]
    d2nd = np.where(has2, dist[np.minimum(nxt, len(r) - 1)], 1 << 20)
    good = (d1 <= max_hamming) & (d1 < ratio * d2nd)
    return _one_to_one(idx_m[r[i1]][good], f[i1][good], d1[good])


def _one_to_one(mi, fi, dd):
    order = np.lexsort((dd, fi))
    fi_s = fi[order]
    first = np.ones(len(fi_s), bool)
    first[1:] = fi_s[1:] != fi_s[:-1]
    keep = order[first]
    return mi[keep], fi[keep], dd[keep]


_BF = cv2.BFMatcher(cv2.NORM_HAMMING)


def match_bruteforce(desc_a: np.ndarray, desc_b: np.ndarray, ratio: float = 0.8, max_hamming: int = 64,
                     cross_check: bool = True):
    """Lowe's ratio test on k=2 nearest neighbours, optionally kept only where b's best match is
    a as well. Returns (idx_a, idx_b)."""
    if len(desc_a) < 2 or len(desc_b) < 2:
        z = np.zeros(0, int)
        return z, z
    knn = _BF.knnMatch(desc_a, desc_b, k=2)
    ia, ib = [], []
    for pair in knn:
        if len(pair) == 2 and pair[0].distance <= max_hamming and pair[0].distance < ratio * pair[1].distance:
            ia.append(pair[0].queryIdx)
            ib.append(pair[0].trainIdx)
    ia, ib = np.array(ia, int), np.array(ib, int)
    if cross_check and len(ia):
        back = _BF.match(desc_b[ib], desc_a)
        agree = np.array([m.trainIdx for m in back]) == ia
        ia, ib = ia[agree], ib[agree]
    return ia, ib
