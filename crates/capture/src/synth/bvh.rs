//! A bounding-volume hierarchy over a triangle mesh for shadow rays
//! (any-hit queries), rebuilt per frame because the mesh deforms.
//!
//! Built top-down by splitting the longest axis of the centroid bounds at the
//! median (`select_nth_unstable`), four triangles a leaf at most; traversal
//! is iterative, nearer child first, with a slab test and Möller–Trumbore.

use glam::Vec3;

const LEAF: usize = 4;

#[derive(Clone, Copy, Debug)]
struct Node {
    lo: Vec3,
    hi: Vec3,
    /// Leaf: first triangle (in `order`); inner: index of the left child
    /// (the right child follows the left subtree at `right`).
    first: u32,
    /// Leaf: triangle count; inner: 0.
    count: u32,
    /// Inner: index of the right child.
    right: u32,
}

/// Triangles with a hierarchy of boxes.
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<Node>,
    /// Triangle vertices, in leaf order: `v0, e1 = v1 - v0, e2 = v2 - v0`.
    tris: Vec<[Vec3; 3]>,
}

impl Bvh {
    /// Builds the hierarchy of `triangles` over `positions`.
    pub fn new(positions: &[Vec3], triangles: &[[u32; 3]]) -> Bvh {
        let mut items: Vec<(Vec3, u32)> = triangles
            .iter()
            .enumerate()
            .map(|(k, t)| {
                let c = (positions[t[0] as usize]
                    + positions[t[1] as usize]
                    + positions[t[2] as usize])
                    / 3.0;
                (c, k as u32)
            })
            .collect();
        let mut nodes = Vec::with_capacity(2 * triangles.len() / LEAF + 1);
        let n = items.len();
        build(&mut nodes, &mut items, 0, n, positions, triangles);
        let tris = items
            .iter()
            .map(|&(_, k)| {
                let t = triangles[k as usize];
                let [a, b, c] = t.map(|i| positions[i as usize]);
                [a, b - a, c - a]
            })
            .collect();
        Bvh { nodes, tris }
    }

    /// True when the ray `origin + t dir`, `t_min < t < t_max`, hits a
    /// triangle (either side).
    pub fn occluded(&self, origin: Vec3, dir: Vec3, t_min: f32, t_max: f32) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let inv = dir.recip();
        let mut stack = [0u32; 64];
        let mut sp = 1;
        stack[0] = 0;
        while sp > 0 {
            sp -= 1;
            let node = &self.nodes[stack[sp] as usize];
            if !slab(node.lo, node.hi, origin, inv, t_max) {
                continue;
            }
            if node.count > 0 {
                let s = node.first as usize;
                for tri in &self.tris[s..s + node.count as usize] {
                    if hit(tri, origin, dir, t_min, t_max) {
                        return true;
                    }
                }
            } else {
                let (l, r) = (stack[sp] + 1, node.right);
                // Visit the child nearer along the ray first (pushed last).
                let (lc, rc) = (&self.nodes[l as usize], &self.nodes[r as usize]);
                let dl = ((lc.lo + lc.hi) * 0.5 - origin).dot(dir);
                let dr = ((rc.lo + rc.hi) * 0.5 - origin).dot(dir);
                if dl < dr {
                    stack[sp] = r;
                    stack[sp + 1] = l;
                } else {
                    stack[sp] = l;
                    stack[sp + 1] = r;
                }
                sp += 2;
            }
        }
        false
    }
}

fn build(
    nodes: &mut Vec<Node>,
    items: &mut [(Vec3, u32)],
    start: usize,
    end: usize,
    positions: &[Vec3],
    triangles: &[[u32; 3]],
) -> u32 {
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    let (mut clo, mut chi) = (lo, hi);
    for &(c, k) in &items[start..end] {
        for &i in &triangles[k as usize] {
            let p = positions[i as usize];
            lo = lo.min(p);
            hi = hi.max(p);
        }
        clo = clo.min(c);
        chi = chi.max(c);
    }
    let index = nodes.len() as u32;
    nodes.push(Node {
        lo,
        hi,
        first: start as u32,
        count: (end - start) as u32,
        right: 0,
    });
    if end - start <= LEAF {
        return index;
    }
    let ext = chi - clo;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mid = (start + end) / 2;
    items[start..end].select_nth_unstable_by(mid - start, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    let left = build(nodes, items, start, mid, positions, triangles);
    debug_assert_eq!(left, index + 1);
    let right = build(nodes, items, mid, end, positions, triangles);
    nodes[index as usize].count = 0;
    nodes[index as usize].right = right;
    index
}

#[inline]
fn slab(lo: Vec3, hi: Vec3, o: Vec3, inv: Vec3, t_max: f32) -> bool {
    let t0 = (lo - o) * inv;
    let t1 = (hi - o) * inv;
    let tn = t0.min(t1).max_element().max(0.0);
    let tf = t0.max(t1).min_element().min(t_max);
    tn <= tf
}

#[inline]
fn hit(tri: &[Vec3; 3], o: Vec3, d: Vec3, t_min: f32, t_max: f32) -> bool {
    let [v0, e1, e2] = *tri;
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-12 {
        return false;
    }
    let inv = 1.0 / det;
    let s = o - v0;
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    let t = e2.dot(q) * inv;
    t > t_min && t < t_max
}

#[cfg(test)]
mod tests {
    use super::*;
    use travatar_core::mesh::procedural;

    #[test]
    fn rays_through_a_sphere_are_blocked_and_others_are_not() {
        let m = procedural::ellipsoid(Vec3::splat(100.0), 24, 32);
        let bvh = Bvh::new(&m.positions, &m.triangles);
        let o = Vec3::new(0.0, 0.0, 300.0);
        assert!(bvh.occluded(o, -Vec3::Z, 0.0, 1e9));
        assert!(!bvh.occluded(o, Vec3::Z, 0.0, 1e9));
        assert!(!bvh.occluded(o, (Vec3::new(0.0, 150.0, 0.0) - o).normalize(), 0.0, 1e9));
        assert!(!bvh.occluded(o, -Vec3::Z, 0.0, 150.0), "stops at t_max");
        // Brute force agrees on random rays.
        for k in 0..200 {
            let a = k as f32 * 0.731;
            let o = Vec3::new(a.sin() * 180.0, (a * 1.7).cos() * 60.0, a.cos() * 180.0);
            let d =
                (Vec3::new((a * 3.1).sin() * 90.0, (a * 2.3).sin() * 90.0, 0.0) - o).normalize();
            let brute = m.triangles.iter().any(|t| {
                let [p0, p1, p2] = t.map(|i| m.positions[i as usize]);
                hit(&[p0, p1 - p0, p2 - p0], o, d, 0.0, 1e9)
            });
            assert_eq!(bvh.occluded(o, d, 0.0, 1e9), brute, "ray {k}");
        }
    }
}
