//! Per-primitive base scale from the spacing of the primitives' anchors on
//! the template (issue 15, item 10).
//!
//! MVP gives every primitive the same base scale, `2 floor(cbrt N)`
//! ([`base_scale`](super::base_scale)). On a UV chart that gives the face
//! more texels than the back of the head, the face's primitives then overlap
//! far more than they need to and the sparse regions' primitives leave gaps.
//! Here each primitive's box follows the patch of surface its texel covers:
//! at the anchor, the texel is the parallelogram spanned by
//! `a = (dp/du) / k` and `b = (dp/dv) / k` (the anchor triangle's UV
//! Jacobian, [`uv_jacobian`]), which measures
//! `s_x = |a|` along the primitive's local x axis (the tangent `t`, along
//! `a`) and `s_y = |a x b| / |a|` along its y axis
//! (perpendicular to `a` in the surface); along the normal the box takes
//! their geometric mean `s_z = sqrt(s_x s_y)`.
//!
//! The factor on the base scale per axis is `f = G / s` (the scale is an
//! inverse half-extent), where `G` is the geometric mean of `sqrt(s_x s_y)`
//! over the primitives, so the factors' logarithms average to zero: the
//! primitives keep MVP's size on the average and only share it out. Each
//! factor is clamped to `[1 / MAX_FACTOR, MAX_FACTOR]`; a primitive whose
//! anchor triangle is degenerate in 3-D keeps factor 1.

use super::frame::uv_jacobian;
use super::layout::PrimitiveLayout;
use crate::{Error, Result};
use glam::Vec3;

/// The largest factor either way on a primitive's base scale.
pub const MAX_FACTOR: f32 = 4.0;

/// The texel's extent `(s_x, s_y)` at one anchor (module docs), or `None`
/// where the anchor triangle's 3-D or UV image is degenerate.
fn texel_extent(p: [Vec3; 3], uv_edges: [glam::Vec2; 2], k: usize) -> Option<(f32, f32)> {
    let (du, dv) = uv_jacobian(p[0], p[1], p[2], uv_edges[0], uv_edges[1])?;
    let (a, b) = (du / k as f32, dv / k as f32);
    let sx = a.length();
    let sy = a.cross(b).length() / sx;
    (sx.is_finite() && sy.is_finite() && sx > 0.0 && sy > 0.0).then_some((sx, sy))
}

/// The factor per local axis `(x, y, z)` on each primitive's base scale for
/// the template `positions` (one per vertex of the layout's topology, any
/// units), in primitive order (module docs).
pub fn spacing_factors(layout: &PrimitiveLayout, positions: &[Vec3]) -> Result<Vec<Vec3>> {
    layout.check_positions(positions)?;
    let extents: Vec<Option<(f32, f32)>> = layout
        .anchors()
        .iter()
        .map(|a| {
            let p = a.vertices.map(|i| positions[i as usize]);
            texel_extent(p, a.uv_edges, layout.k())
        })
        .collect();
    let logs: Vec<f64> = extents
        .iter()
        .flatten()
        .map(|(sx, sy)| 0.5 * ((*sx as f64).ln() + (*sy as f64).ln()))
        .collect();
    if logs.is_empty() {
        return Err(Error::invalid(
            "primitive spacing: every anchor triangle is degenerate on the template",
        ));
    }
    let log_g = logs.iter().sum::<f64>() / logs.len() as f64;
    let factor = |s: f64| ((log_g - s.ln()).exp() as f32).clamp(1.0 / MAX_FACTOR, MAX_FACTOR);
    Ok(extents
        .iter()
        .map(|e| match e {
            Some((sx, sy)) => {
                let (sx, sy) = (*sx as f64, *sy as f64);
                Vec3::new(factor(sx), factor(sy), factor((sx * sy).sqrt()))
            }
            None => Vec3::ONE,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{Mesh, procedural};

    fn assert_close(a: Vec3, b: Vec3) {
        assert!(a.abs_diff_eq(b, 1e-4), "{a} vs {b}");
    }

    #[test]
    fn a_uniform_chart_keeps_one_scale_per_axis_from_its_aspect() {
        // 200 x 100 mm on the square UV chart: a texel is twice as wide as
        // it is tall, so x gets half the scale of y and z the mean.
        let mesh = procedural::grid(4, 4, 200.0, 100.0);
        let layout = PrimitiveLayout::new(&mesh, 8).unwrap();
        let f = spacing_factors(&layout, &mesh.positions).unwrap();
        let s = 2f32.sqrt();
        for v in &f {
            assert_close(*v, Vec3::new(1.0 / s, s, 1.0));
        }
        // A square texel everywhere: every factor is 1.
        let sq = procedural::grid(4, 4, 100.0, 100.0);
        let f = spacing_factors(&PrimitiveLayout::new(&sq, 8).unwrap(), &sq.positions).unwrap();
        assert!(f.iter().all(|v| v.abs_diff_eq(Vec3::ONE, 1e-5)));
    }

    #[test]
    fn denser_texels_get_smaller_boxes_and_the_logs_average_to_zero() {
        // The right half of the grid is stretched 3x along x: its texels are
        // 3x wider, so its primitives' x scale is a third of the left's.
        let mut mesh = procedural::grid(4, 4, 100.0, 100.0);
        for p in &mut mesh.positions {
            if p.x > 0.0 {
                p.x *= 3.0;
            }
        }
        let layout = PrimitiveLayout::new(&mesh, 8).unwrap();
        let f = spacing_factors(&layout, &mesh.positions).unwrap();
        let (left, right) = (f[8 * 3 + 1], f[8 * 3 + 6]);
        assert!((left.x / right.x - 3.0).abs() < 1e-4, "{left} {right}");
        assert!((left.y - right.y).abs() < 1e-5 && left.z > right.z);
        let mean_log: f32 = f
            .iter()
            .map(|v| v.x.ln() + v.y.ln() + v.z.ln())
            .sum::<f32>()
            / (3 * f.len()) as f32;
        assert!(mean_log.abs() < 1e-5, "{mean_log}");
    }

    #[test]
    fn factors_are_clamped_and_degenerate_anchors_keep_one() {
        // A 1 x 1000 mm strip: x would need 1/31.6, clamped.
        let mesh = procedural::grid(2, 2, 1000.0, 1.0);
        let layout = PrimitiveLayout::new(&mesh, 4).unwrap();
        let f = spacing_factors(&layout, &mesh.positions).unwrap();
        assert!(
            f.iter()
                .all(|v| v.x == 1.0 / MAX_FACTOR && v.y == MAX_FACTOR)
        );
        // Everything collapsed to a point: an error that says so.
        let flat = Mesh::new(
            vec![Vec3::ZERO; mesh.positions.len()],
            mesh.uvs.clone(),
            mesh.triangles.clone(),
        )
        .unwrap();
        let e = spacing_factors(&layout, &flat.positions).unwrap_err();
        assert!(e.to_string().contains("degenerate"), "{e}");
        // One collapsed triangle among good ones keeps factor 1.
        let mut one = procedural::grid(2, 2, 100.0, 100.0);
        let layout = PrimitiveLayout::new(&one, 4).unwrap();
        let t = layout.anchors()[0].vertices;
        one.positions[t[1] as usize] = one.positions[t[0] as usize];
        one.positions[t[2] as usize] = one.positions[t[0] as usize];
        let f = spacing_factors(&layout, &one.positions).unwrap();
        assert_eq!(f[0], Vec3::ONE);
    }

    #[test]
    fn positions_of_another_topology_are_refused() {
        let mesh = procedural::grid(2, 2, 1.0, 1.0);
        let layout = PrimitiveLayout::new(&mesh, 4).unwrap();
        assert!(spacing_factors(&layout, &[Vec3::ZERO; 3]).is_err());
    }
}
