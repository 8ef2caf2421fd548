//! Acceleration structure: a bounding volume hierarchy over the primitives'
//! model-space axis-aligned boxes (top-down, median split on the longest axis
//! of the centroids, up to [`LEAF_SIZE`] primitives per leaf). Per ray it
//! gathers every primitive whose box the ray crosses, with the entry and exit
//! `t`, once; the marcher then steps through that list.

use super::camera::slab;
use super::sample::LocalMap;
use glam::Vec3;

/// Most primitives in one leaf.
pub const LEAF_SIZE: usize = 4;

/// The model-space axis-aligned box of a primitive, padded by a relative
/// `1e-5` so that the box test never rejects a sample the exact inside test
/// (`|y_i| < 1`) would accept. Works for any invertible `diag(s) R^T`.
pub fn aabb(map: &LocalMap) -> (Vec3, Vec3) {
    let inv = map.a.inverse();
    let centre = -(inv * map.b);
    let half = inv.x_axis.abs() + inv.y_axis.abs() + inv.z_axis.abs();
    let half = half * (1.0 + 1e-5) + Vec3::splat(1e-6);
    (centre - half, centre + half)
}

/// One primitive whose box a ray crosses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Where the ray enters the box.
    pub t_in: f32,
    /// Where it leaves.
    pub t_out: f32,
    /// Primitive index.
    pub prim: u32,
}

#[derive(Clone, Copy, Debug)]
struct Node {
    lo: Vec3,
    hi: Vec3,
    /// Leaf: first entry in `order`; inner node: index of the left child (the
    /// right child follows it).
    first: u32,
    /// Leaf: number of primitives (> 0); inner node: 0.
    count: u32,
}

/// A BVH over primitive boxes.
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<Node>,
    /// Primitive indices in leaf order.
    order: Vec<u32>,
    /// Their boxes, in leaf order.
    boxes: Vec<(Vec3, Vec3)>,
}

impl Bvh {
    /// Builds the hierarchy over the boxes of `maps` (one per primitive).
    pub fn build(maps: &[LocalMap]) -> Self {
        let boxes: Vec<(Vec3, Vec3)> = maps.iter().map(aabb).collect();
        let mut order: Vec<u32> = (0..maps.len() as u32).collect();
        let mut nodes = vec![Node {
            lo: Vec3::ZERO,
            hi: Vec3::ZERO,
            first: 0,
            count: 0,
        }];
        if !maps.is_empty() {
            build_node(&mut nodes, 0, &boxes, &mut order, 0);
        }
        let leaf_boxes = order.iter().map(|&p| boxes[p as usize]).collect();
        Bvh {
            nodes,
            order,
            boxes: leaf_boxes,
        }
    }

    /// Appends to `out` every primitive whose box the ray (origin `o`,
    /// `inv_dir = 1/dir`) crosses within `[t0, t1]`, with its entry and exit
    /// clipped to that range. The order is the tree's, not sorted.
    pub fn gather(&self, o: Vec3, inv_dir: Vec3, t0: f32, t1: f32, out: &mut Vec<Hit>) {
        if self.order.is_empty() {
            return;
        }
        let mut stack = [0u32; 64];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let node = self.nodes[stack[top] as usize];
            let Some((a, b)) = slab(o, inv_dir, node.lo, node.hi) else {
                continue;
            };
            if a > t1 || b < t0 {
                continue;
            }
            if node.count > 0 {
                let first = node.first as usize;
                for k in first..first + node.count as usize {
                    let (lo, hi) = self.boxes[k];
                    if let Some((a, b)) = slab(o, inv_dir, lo, hi) {
                        let (a, b) = (a.max(t0), b.min(t1));
                        if a <= b {
                            out.push(Hit {
                                t_in: a,
                                t_out: b,
                                prim: self.order[k],
                            });
                        }
                    }
                }
            } else {
                stack[top] = node.first;
                stack[top + 1] = node.first + 1;
                top += 2;
            }
        }
    }
}

fn build_node(
    nodes: &mut Vec<Node>,
    at: usize,
    boxes: &[(Vec3, Vec3)],
    order: &mut [u32],
    first: usize,
) {
    let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
    let (mut clo, mut chi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
    for &p in order.iter() {
        let (a, b) = boxes[p as usize];
        lo = lo.min(a);
        hi = hi.max(b);
        let c = (a + b) * 0.5;
        clo = clo.min(c);
        chi = chi.max(c);
    }
    if order.len() <= LEAF_SIZE {
        nodes[at] = Node {
            lo,
            hi,
            first: first as u32,
            count: order.len() as u32,
        };
        return;
    }
    let ext = chi - clo;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mid = order.len() / 2;
    let key = |p: &u32| {
        let (a, b) = boxes[*p as usize];
        a[axis] + b[axis]
    };
    order.select_nth_unstable_by(mid, |p, q| key(p).total_cmp(&key(q)));
    let left = nodes.len();
    let blank = Node {
        lo,
        hi,
        first: 0,
        count: 0,
    };
    nodes.push(blank);
    nodes.push(blank);
    nodes[at] = Node {
        lo,
        hi,
        first: left as u32,
        count: 0,
    };
    let (l, r) = order.split_at_mut(mid);
    build_node(nodes, left, boxes, l, first);
    build_node(nodes, left + 1, boxes, r, first + mid);
}
