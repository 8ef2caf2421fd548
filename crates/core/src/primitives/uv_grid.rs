//! A uniform grid over the UV square indexing UV triangles, for the two
//! queries of the primitive layout: which triangle contains a point, and
//! which triangle is nearest to it (with the barycentrics of the nearest
//! point). Everything is in f64.

use glam::DVec2;

/// Barycentric slack for "inside" (points on shared edges belong to the
/// lowest-numbered triangle).
const INSIDE_EPS: f64 = 1e-9;

/// A triangle of the UV chart.
#[derive(Clone, Copy, Debug)]
pub(crate) struct UvTriangle {
    pub index: u32,
    pub a: DVec2,
    pub b: DVec2,
    pub c: DVec2,
}

/// Bucket grid over `[0, 1]^2`; each cell lists (ascending) the triangles
/// whose UV bounding box overlaps it.
pub(crate) struct UvGrid {
    res: usize,
    tris: Vec<UvTriangle>,
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
}

impl UvGrid {
    /// Builds the grid over the given (non-degenerate) triangles, about one
    /// triangle per cell.
    pub fn new(tris: Vec<UvTriangle>) -> Self {
        let res = ((tris.len() as f64).sqrt().ceil() as usize).clamp(1, 2048);
        let range = |t: &UvTriangle| {
            let lo = t.a.min(t.b).min(t.c);
            let hi = t.a.max(t.b).max(t.c);
            let cell = |x: f64| ((x * res as f64).floor().max(0.0) as usize).min(res - 1);
            (cell(lo.x), cell(hi.x), cell(lo.y), cell(hi.y))
        };
        let mut counts = vec![0u32; res * res + 1];
        for t in &tris {
            let (x0, x1, y0, y1) = range(t);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    counts[y * res + x + 1] += 1;
                }
            }
        }
        for i in 0..res * res {
            counts[i + 1] += counts[i];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; counts[res * res] as usize];
        for (k, t) in tris.iter().enumerate() {
            let (x0, x1, y0, y1) = range(t);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let c = y * res + x;
                    items[fill[c] as usize] = k as u32;
                    fill[c] += 1;
                }
            }
        }
        UvGrid {
            res,
            tris,
            cell_start: counts,
            cell_items: items,
        }
    }

    fn cell_of(&self, p: DVec2) -> (usize, usize) {
        let c = |x: f64| ((x * self.res as f64).floor().max(0.0) as usize).min(self.res - 1);
        (c(p.x), c(p.y))
    }

    fn cell(&self, x: usize, y: usize) -> &[u32] {
        let c = y * self.res + x;
        &self.cell_items[self.cell_start[c] as usize..self.cell_start[c + 1] as usize]
    }

    /// The lowest-numbered triangle containing `p`, with barycentrics.
    pub fn containing(&self, p: DVec2) -> Option<(u32, [f64; 3])> {
        let (x, y) = self.cell_of(p);
        self.cell(x, y)
            .iter()
            .filter_map(|&k| {
                let t = &self.tris[k as usize];
                let w = barycentric(p, t.a, t.b, t.c);
                (w.iter().all(|&x| x >= -INSIDE_EPS)).then(|| (t.index, clamp_bary(w)))
            })
            .min_by_key(|(i, _)| *i)
    }

    /// The triangle nearest to `p` (ties: the lowest-numbered), with the
    /// barycentrics of the nearest point on it.
    pub fn nearest(&self, p: DVec2) -> Option<(u32, [f64; 3])> {
        let (cx, cy) = self.cell_of(p);
        let cell = 1.0 / self.res as f64;
        let mut best: Option<(f64, u32, [f64; 3])> = None;
        for r in 0..=self.res {
            if let Some((d2, _, _)) = best {
                // Every cell of ring r is at least (r - 1) cells away.
                let lb = (r as f64 - 1.0).max(0.0) * cell;
                if lb * lb > d2 {
                    break;
                }
            }
            let (x0, x1) = (cx as isize - r as isize, cx as isize + r as isize);
            let (y0, y1) = (cy as isize - r as isize, cy as isize + r as isize);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let on_ring = x == x0 || x == x1 || y == y0 || y == y1;
                    let inside =
                        x >= 0 && y >= 0 && (x as usize) < self.res && (y as usize) < self.res;
                    if !on_ring || !inside {
                        continue;
                    }
                    for &k in self.cell(x as usize, y as usize) {
                        let t = &self.tris[k as usize];
                        let (q, w) = closest_point(p, t.a, t.b, t.c);
                        let d2 = (q - p).length_squared();
                        let better = match best {
                            None => true,
                            Some((bd, bi, _)) => d2 < bd || (d2 == bd && t.index < bi),
                        };
                        if better {
                            best = Some((d2, t.index, w));
                        }
                    }
                }
            }
        }
        best.map(|(_, i, w)| (i, w))
    }
}

/// Barycentric coordinates of `p` in triangle `(a, b, c)` (any sign).
pub(crate) fn barycentric(p: DVec2, a: DVec2, b: DVec2, c: DVec2) -> [f64; 3] {
    let (v0, v1, v2) = (b - a, c - a, p - a);
    let den = v0.perp_dot(v1);
    let wb = v2.perp_dot(v1) / den;
    let wc = v0.perp_dot(v2) / den;
    [1.0 - wb - wc, wb, wc]
}

fn clamp_bary(w: [f64; 3]) -> [f64; 3] {
    let w = w.map(|x| x.max(0.0));
    let s = w[0] + w[1] + w[2];
    w.map(|x| x / s)
}

/// Nearest point of triangle `(a, b, c)` to `p` and its barycentrics
/// (Ericson, Real-Time Collision Detection, 5.1.5).
pub(crate) fn closest_point(p: DVec2, a: DVec2, b: DVec2, c: DVec2) -> (DVec2, [f64; 3]) {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, [1.0, 0.0, 0.0]);
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return (b, [0.0, 1.0, 0.0]);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (a + v * ab, [1.0 - v, v, 0.0]);
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return (c, [0.0, 0.0, 1.0]);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (a + w * ac, [1.0 - w, 0.0, w]);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + w * (c - b), [0.0, 1.0 - w, w]);
    }
    let den = 1.0 / (va + vb + vc);
    let (v, w) = (vb * den, vc * den);
    (a + ab * v + ac * w, [1.0 - v - w, v, w])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closest_point_regions() {
        let (a, b, c) = (DVec2::ZERO, DVec2::X, DVec2::Y);
        let (q, w) = closest_point(DVec2::new(-1.0, -1.0), a, b, c);
        assert_eq!((q, w), (a, [1.0, 0.0, 0.0]));
        let (q, w) = closest_point(DVec2::new(0.5, -1.0), a, b, c);
        assert_eq!(q, DVec2::new(0.5, 0.0));
        assert!((w[1] - 0.5).abs() < 1e-12);
        let (q, w) = closest_point(DVec2::new(1.0, 1.0), a, b, c);
        assert!((q - DVec2::new(0.5, 0.5)).length() < 1e-12);
        assert!((w[1] - 0.5).abs() < 1e-12 && (w[2] - 0.5).abs() < 1e-12);
        let (q, w) = closest_point(DVec2::new(0.2, 0.3), a, b, c);
        assert!((q - DVec2::new(0.2, 0.3)).length() < 1e-12);
        assert!((w[0] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn nearest_matches_brute_force() {
        // Small triangles scattered on a lattice, queries everywhere.
        let mut tris = Vec::new();
        for i in 0..7 {
            for j in 0..5 {
                let o = DVec2::new(0.05 + i as f64 * 0.13, 0.1 + j as f64 * 0.17);
                tris.push(UvTriangle {
                    index: tris.len() as u32,
                    a: o,
                    b: o + DVec2::new(0.04, 0.01),
                    c: o + DVec2::new(0.01, 0.05),
                });
            }
        }
        let grid = UvGrid::new(tris.clone());
        for qi in 0..40 {
            for qj in 0..40 {
                let p = DVec2::new((qi as f64 + 0.5) / 40.0, (qj as f64 + 0.5) / 40.0);
                let (i, _) = grid.nearest(p).unwrap();
                let best = tris
                    .iter()
                    .map(|t| (closest_point(p, t.a, t.b, t.c).0 - p).length())
                    .fold(f64::INFINITY, f64::min);
                let t = &tris[i as usize];
                let d = (closest_point(p, t.a, t.b, t.c).0 - p).length();
                assert!((d - best).abs() < 1e-12, "{p}: {d} vs {best}");
            }
        }
    }
}
