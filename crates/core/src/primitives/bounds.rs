//! The oriented box of a primitive and its axis-aligned bounds.

use super::Primitive;
use glam::Vec3;

/// An axis-aligned box `[min, max]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: Vec3,
    /// Upper corner.
    pub max: Vec3,
}

impl Aabb {
    /// The empty box (`min = +inf`, `max = -inf`), the identity of
    /// [`Aabb::union`].
    pub const EMPTY: Aabb = Aabb {
        min: Vec3::INFINITY,
        max: Vec3::NEG_INFINITY,
    };

    /// The smallest box holding both.
    pub fn union(self, other: Aabb) -> Aabb {
        Aabb {
            min: self.min.min(other.min),
            max: self.max.max(other.max),
        }
    }

    /// Whether `p` is inside or on the boundary, with slack `eps`.
    pub fn contains(&self, p: Vec3, eps: f32) -> bool {
        p.cmpge(self.min - eps).all() && p.cmple(self.max + eps).all()
    }

    /// `max - min`.
    pub fn size(&self) -> Vec3 {
        self.max - self.min
    }

    /// Centre.
    pub fn center(&self) -> Vec3 {
        0.5 * (self.min + self.max)
    }
}

impl Primitive {
    /// Half-extent along each local axis, `1 / scale`.
    pub fn half_extents(&self) -> Vec3 {
        self.scale.recip()
    }

    /// Local coordinates `y = scale * R^T (x - position)` of a model-space
    /// point (inside when every `|y_i| < 1`).
    pub fn to_local(&self, x: Vec3) -> Vec3 {
        self.scale * (self.rotation.transpose() * (x - self.position))
    }

    /// Whether `x` is strictly inside the box.
    pub fn contains(&self, x: Vec3) -> bool {
        self.to_local(x).abs().max_element() < 1.0
    }

    /// The 8 corners: corner `i` has local coordinate `-1` or `+1` along
    /// axis `a` as bit `a` of `i` is 0 or 1.
    pub fn corners(&self) -> [Vec3; 8] {
        let h = self.half_extents();
        std::array::from_fn(|i| {
            let s = Vec3::new(
                if i & 1 == 0 { -1.0 } else { 1.0 },
                if i & 2 == 0 { -1.0 } else { 1.0 },
                if i & 4 == 0 { -1.0 } else { 1.0 },
            );
            self.position + self.rotation * (s * h)
        })
    }

    /// The tight axis-aligned bounds of the box: half-size along world axis
    /// `i` is `sum_j |R_ij| / scale_j`.
    pub fn aabb(&self) -> Aabb {
        let h = self.half_extents();
        let r = self.rotation;
        let e = r.x_axis.abs() * h.x + r.y_axis.abs() * h.y + r.z_axis.abs() * h.z;
        Aabb {
            min: self.position - e,
            max: self.position + e,
        }
    }
}

/// The bounds of all primitives ([`Aabb::EMPTY`] for none).
pub fn aabb_of(prims: &[Primitive]) -> Aabb {
    prims.iter().fold(Aabb::EMPTY, |b, p| b.union(p.aabb()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::primitives::rodrigues;

    fn prim() -> Primitive {
        Primitive {
            position: Vec3::new(0.1, -0.2, 0.3),
            rotation: rodrigues(Vec3::new(0.4, -0.7, 0.2)),
            scale: Vec3::new(50.0, 25.0, 80.0),
        }
    }

    #[test]
    fn aabb_contains_the_corners_and_is_tight() {
        let p = prim();
        let b = p.aabb();
        let c = p.corners();
        for x in c {
            assert!(b.contains(x, 1e-6));
            assert!(p.to_local(x).abs().abs_diff_eq(Vec3::ONE, 1e-4));
        }
        // Tight: each face of the AABB is touched by a corner.
        let lo = c.iter().fold(Vec3::INFINITY, |a, x| a.min(*x));
        let hi = c.iter().fold(Vec3::NEG_INFINITY, |a, x| a.max(*x));
        assert!(lo.abs_diff_eq(b.min, 1e-6) && hi.abs_diff_eq(b.max, 1e-6));
        assert!(p.contains(p.position));
        assert!(!p.contains(c[3] * 1.01 + 0.01));
    }

    #[test]
    fn axis_aligned_box() {
        let p = Primitive {
            position: Vec3::ONE,
            rotation: glam::Mat3::IDENTITY,
            scale: Vec3::new(2.0, 4.0, 1.0),
        };
        let b = p.aabb();
        assert_eq!(b.min, Vec3::new(0.5, 0.75, 0.0));
        assert_eq!(b.max, Vec3::new(1.5, 1.25, 2.0));
        assert_eq!(p.corners()[0], b.min);
        assert_eq!(p.corners()[7], b.max);
        let all = aabb_of(&[p, prim()]);
        assert!(all.contains(b.min, 0.0) && all.contains(prim().aabb().max, 0.0));
        assert_eq!(aabb_of(&[]), Aabb::EMPTY);
    }
}
