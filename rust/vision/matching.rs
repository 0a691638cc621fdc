//! Guided descriptor matching, as ORB-SLAM2's SearchByProjection: each projected map point
//! looks only at the features within a radius of where it should be, takes the one at the
//! smallest Hamming distance if it passes the absolute and ratio tests, and a feature keeps
//! only its best map point (one-to-one).
//!
//! Features are bucketed on a grid whose cells are at least the radius, so the 3x3 cells
//! around a projection hold every candidate; descriptors are 32 bytes compared as four u64.

use crate::error::{data_err, CoreResult};

pub const DESC_BYTES: usize = 32;

/// A match: map point index, feature index, Hamming distance.
pub type Match = (usize, usize, u32);

#[inline]
fn hamming(a: &[u8], b: &[u8]) -> u32 {
    let mut d = 0u32;
    for k in 0..4 {
        let x = u64::from_le_bytes(a[8 * k..8 * k + 8].try_into().expect("32-byte descriptor"));
        let y = u64::from_le_bytes(b[8 * k..8 * k + 8].try_into().expect("32-byte descriptor"));
        d += (x ^ y).count_ones();
    }
    d
}

/// Matches `proj_uv` (M,2) projected map points with descriptors `map_desc` (M,32) against the
/// features at `feat_uv` (N,2) with `feat_desc` (N,32). Returns the one-to-one matches sorted by
/// feature index.
pub fn match_projected(proj_uv: &[f64], map_desc: &[u8], feat_uv: &[f64], feat_desc: &[u8], radius_px: f64, max_hamming: u32,
                       ratio: f64) -> CoreResult<Vec<Match>> {
    let m = proj_uv.len() / 2;
    let n = feat_uv.len() / 2;
    if proj_uv.len() % 2 != 0 || feat_uv.len() % 2 != 0 || map_desc.len() != m * DESC_BYTES || feat_desc.len() != n * DESC_BYTES {
        return data_err("match_projected: expected (M,2) and (M,32) map arrays, (N,2) and (N,32) feature arrays");
    }
    if !(radius_px.is_finite() && radius_px > 0.0 && ratio.is_finite() && ratio > 0.0) {
        return data_err("match_projected: radius and ratio must be finite and > 0");
    }
    if m == 0 || n == 0 {
        return Ok(Vec::new());
    }
    let cell = radius_px.max(8.0);
    let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
    let mut fc = Vec::with_capacity(n);
    for j in 0..n {
        let (u, v) = (feat_uv[2 * j], feat_uv[2 * j + 1]);
        if !(u.is_finite() && v.is_finite()) {
            fc.push(None);
            continue;
        }
        let (cx, cy) = ((u / cell).floor() as i64, (v / cell).floor() as i64);
        x0 = x0.min(cx);
        y0 = y0.min(cy);
        x1 = x1.max(cx);
        y1 = y1.max(cy);
        fc.push(Some((cx, cy)));
    }
    if x0 > x1 {
        return Ok(Vec::new());
    }
    let (nx, ny) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
    if nx.saturating_mul(ny) > 1 << 24 {
        return data_err("match_projected: features spread over too many grid cells (pixel coordinates out of range?)");
    }
    // features grouped by cell (CSR)
    let mut start = vec![0usize; nx * ny + 1];
    for c in fc.iter().flatten() {
        start[((c.1 - y0) as usize) * nx + (c.0 - x0) as usize + 1] += 1;
    }
    for k in 0..nx * ny {
        start[k + 1] += start[k];
    }
    let mut fill = start.clone();
    let mut order = vec![0usize; n];
    for (j, c) in fc.iter().enumerate() {
        if let Some((cx, cy)) = c {
            let id = ((cy - y0) as usize) * nx + (cx - x0) as usize;
            order[fill[id]] = j;
            fill[id] += 1;
        }
    }
    let r2 = radius_px * radius_px;
    // best map point per feature: (distance, map index)
    let mut best_of_feat: Vec<Option<(u32, usize)>> = vec![None; n];
    for i in 0..m {
        let (u, v) = (proj_uv[2 * i], proj_uv[2 * i + 1]);
        if !(u.is_finite() && v.is_finite()) {
            continue;
        }
        let (pcx, pcy) = ((u / cell).floor() as i64, (v / cell).floor() as i64);
        let md = &map_desc[DESC_BYTES * i..DESC_BYTES * (i + 1)];
        let (mut d1, mut d2, mut j1) = (u32::MAX, u32::MAX, usize::MAX);
        for cy in pcy - 1..=pcy + 1 {
            if cy < y0 || cy > y1 {
                continue;
            }
            for cx in pcx - 1..=pcx + 1 {
                if cx < x0 || cx > x1 {
                    continue;
                }
                let id = ((cy - y0) as usize) * nx + (cx - x0) as usize;
                for &j in &order[start[id]..start[id + 1]] {
                    let (du, dv) = (feat_uv[2 * j] - u, feat_uv[2 * j + 1] - v);
                    if du * du + dv * dv > r2 {
                        continue;
                    }
                    let d = hamming(md, &feat_desc[DESC_BYTES * j..DESC_BYTES * (j + 1)]);
                    if d < d1 || (d == d1 && j < j1) {
                        d2 = d1;
                        d1 = d;
                        j1 = j;
                    } else if d < d2 {
                        d2 = d;
                    }
                }
            }
        }
        if j1 == usize::MAX || d1 > max_hamming || (d1 as f64) >= ratio * (d2 as f64) {
            continue;
        }
        match best_of_feat[j1] {
            Some((d, _)) if d <= d1 => {}
            _ => best_of_feat[j1] = Some((d1, i)),
        }
    }
    Ok(best_of_feat.iter().enumerate().filter_map(|(j, b)| b.map(|(d, i)| (i, j, d))).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn desc(seed: u8) -> Vec<u8> {
        (0..32u8).map(|k| seed.wrapping_mul(31).wrapping_add(k.wrapping_mul(17))).collect()
    }

    #[test]
    fn finds_the_feature_near_the_projection_and_keeps_matches_one_to_one() {
        // three features; map point 0 projects near feature 1 and has its descriptor
        let feat_uv = [10.0, 10.0, 50.0, 50.0, 52.0, 51.0];
        let mut feat_desc = desc(1);
        feat_desc.extend(desc(2));
        let mut near_copy = desc(2);
        near_copy[0] ^= 0b1; // a second, slightly worse candidate right beside it
        feat_desc.extend(near_copy);
        let proj = [51.0, 50.0, 51.5, 50.5];
        let mut map_desc = desc(2);
        map_desc.extend(desc(2));
        let m = match_projected(&proj, &map_desc, &feat_uv, &feat_desc, 5.0, 50, 0.99).unwrap();
        // both map points want feature 1 (distance 0); it keeps one of them
        assert_eq!(m.len(), 1);
        assert_eq!(m[0].1, 1);
        assert_eq!(m[0].2, 0);
        // outside the radius: nothing
        assert!(match_projected(&[200.0, 200.0], &desc(2), &feat_uv, &feat_desc, 5.0, 50, 0.9).unwrap().is_empty());
        // bad shapes are errors, not panics
        assert!(match_projected(&proj, &map_desc[..10], &feat_uv, &feat_desc, 5.0, 50, 0.9).is_err());
    }
}
