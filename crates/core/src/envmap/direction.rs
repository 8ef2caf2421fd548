//! The project's lat-long convention: pixels, directions and solid angles.

use glam::DVec3;
use std::f64::consts::PI;

/// World direction (y up, unit length) of the centre of pixel `(i, j)` of a
/// `width x height` lat-long map.
pub fn pixel_direction(i: usize, j: usize, width: usize, height: usize) -> DVec3 {
    let u = (i as f64 + 0.5) / width as f64;
    let v = (j as f64 + 0.5) / height as f64;
    uv_direction(u, v)
}

/// World direction of map coordinates `(u, v)` in `[0, 1]^2`.
pub fn uv_direction(u: f64, v: f64) -> DVec3 {
    let phi = 2.0 * PI * u - PI;
    let theta = PI * v;
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    DVec3::new(st * sp, ct, -st * cp)
}

/// Map coordinates `(u, v)` in `[0, 1]^2` of a world direction (need not be
/// unit length; must not be zero). The inverse of [`uv_direction`].
pub fn direction_uv(d: DVec3) -> (f64, f64) {
    let d = d.normalize();
    let theta = d.y.clamp(-1.0, 1.0).acos();
    let phi = d.x.atan2(-d.z);
    ((phi + PI) / (2.0 * PI), theta / PI)
}

/// The pixel `(i, j)` that contains direction `d`.
pub fn direction_pixel(d: DVec3, width: usize, height: usize) -> (usize, usize) {
    let (u, v) = direction_uv(d);
    let i = ((u * width as f64) as usize).min(width - 1);
    let j = ((v * height as f64) as usize).min(height - 1);
    (i, j)
}

/// Solid angle (steradians) of any pixel of row `j`:
/// `(2 pi / W) (pi / H) sin(theta_j)`.
pub fn row_solid_angle(j: usize, width: usize, height: usize) -> f64 {
    let theta = PI * (j as f64 + 0.5) / height as f64;
    (2.0 * PI / width as f64) * (PI / height as f64) * theta.sin()
}

/// Rotates `d` by `degrees` about +y (right-handed: +x turns towards -z).
pub fn rotate_about_y(d: DVec3, degrees: f64) -> DVec3 {
    glam::DQuat::from_rotation_y(degrees.to_radians()) * d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn convention_landmarks() {
        // Centre of the map is -z, the top row is up, u = 0.75 is +x.
        assert!((uv_direction(0.5, 0.5) - DVec3::NEG_Z).length() < 1e-12);
        assert!((uv_direction(0.3, 0.0) - DVec3::Y).length() < 1e-12);
        assert!((uv_direction(0.75, 0.5) - DVec3::X).length() < 1e-12);
        assert!((uv_direction(0.0, 0.5) - DVec3::Z).length() < 1e-12);
    }

    #[test]
    fn uv_round_trip() {
        for &(u, v) in &[(0.1, 0.2), (0.5, 0.5), (0.9, 0.7), (0.26, 0.99)] {
            let (u2, v2) = direction_uv(uv_direction(u, v));
            assert!(
                (u - u2).abs() < 1e-12 && (v - v2).abs() < 1e-12,
                "{u},{v} -> {u2},{v2}"
            );
        }
    }

    #[test]
    fn solid_angles_sum_to_sphere() {
        let (w, h) = (64, 32);
        let total: f64 = (0..h).map(|j| row_solid_angle(j, w, h) * w as f64).sum();
        assert!((total - 4.0 * PI).abs() < 4.0 * PI * 2e-3, "{total}");
    }
}
