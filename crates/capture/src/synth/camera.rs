//! The rig's cameras at a preset's image size, and the fast single-precision
//! projection the renderer uses.
//!
//! A camera is scaled from its full sensor size so that its long side has the
//! preset's length, keeping the aspect ratio (rounded to whole pixels) and the
//! field of view: `fx' = fx * w'/w`, `fy' = fy * h'/h`, and the principal
//! point follows the pixel grid (`cx' = (cx + 0.5) w'/w - 0.5`, OpenCV pixel
//! centres at integers). Rounding leaves `fx'/fy'` within 0.3 % of `fx/fy`.

use glam::{DVec2, DVec3, Mat3, Vec2, Vec3};
use travatar_core::rig::Camera;

/// `cam` scaled so that its longer side is `long_side` pixels.
pub fn scale_camera(cam: &Camera, long_side: u32) -> Camera {
    let long = cam.width.max(cam.height) as f64;
    let s = long_side as f64 / long;
    let w = ((cam.width as f64 * s).round() as u32).max(1);
    let h = ((cam.height as f64 * s).round() as u32).max(1);
    let (sx, sy) = (w as f64 / cam.width as f64, h as f64 / cam.height as f64);
    let k = cam.k;
    let mut out = cam.clone();
    out.width = w;
    out.height = h;
    out.k = [
        [k[0][0] * sx, k[0][1] * sx, (k[0][2] + 0.5) * sx - 0.5],
        [0.0, k[1][1] * sy, (k[1][2] + 0.5) * sy - 0.5],
        [0.0, 0.0, 1.0],
    ];
    out
}

/// A camera ready for rendering (f32), possibly supersampled.
#[derive(Clone, Debug)]
pub struct View {
    /// The rig camera (at the output size).
    pub camera: Camera,
    /// Camera centre in world mm.
    pub centre: Vec3,
    rot: Mat3,
    t: Vec3,
}

impl View {
    /// A view of `camera`.
    pub fn new(camera: Camera) -> View {
        let r = camera.rotation();
        View {
            centre: camera.centre().as_vec3(),
            rot: r.as_mat3(),
            t: DVec3::from(camera.t).as_vec3(),
            camera,
        }
    }

    /// Output width and height.
    pub fn size(&self) -> (usize, usize) {
        (self.camera.width as usize, self.camera.height as usize)
    }

    /// World point to camera coordinates (mm).
    #[inline]
    pub fn to_camera(&self, x: Vec3) -> Vec3 {
        self.rot * x + self.t
    }

    /// Pixel position at `ss` times the output resolution and camera depth
    /// of a world point; `None` behind the camera.
    #[inline]
    pub fn project(&self, x: Vec3, ss: f32) -> Option<(Vec2, f32)> {
        let p = self.to_camera(x);
        if p.z <= 1e-3 {
            return None;
        }
        let (xn, yn) = (p.x / p.z, p.y / p.z);
        let [k1, k2, p1, p2, k3] = self.camera.dist.map(|v| v as f32);
        let (xd, yd) = if k1 == 0.0 && k2 == 0.0 && p1 == 0.0 && p2 == 0.0 && k3 == 0.0 {
            (xn, yn)
        } else {
            let r2 = xn * xn + yn * yn;
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            (
                xn * radial + 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn),
                yn * radial + p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn,
            )
        };
        let k = &self.camera.k;
        let px = (k[0][0] * xd as f64 + k[0][1] * yd as f64 + k[0][2]) as f32;
        let py = (k[1][1] * yd as f64 + k[1][2]) as f32;
        Some((Vec2::new((px + 0.5) * ss - 0.5, (py + 0.5) * ss - 0.5), p.z))
    }

    /// The world direction (unit) of the ray through output pixel `(x, y)`
    /// (pixel centres at integers), undistorting iteratively.
    pub fn ray(&self, x: f64, y: f64) -> Vec3 {
        let k = &self.camera.k;
        let yd = (y - k[1][2]) / k[1][1];
        let xd = (x - k[0][2] - k[0][1] * yd) / k[0][0];
        let [k1, k2, p1, p2, k3] = self.camera.dist;
        let mut p = DVec2::new(xd, yd);
        if self.camera.dist != [0.0; 5] {
            for _ in 0..20 {
                let r2 = p.length_squared();
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                let dx = 2.0 * p1 * p.x * p.y + p2 * (r2 + 2.0 * p.x * p.x);
                let dy = p1 * (r2 + 2.0 * p.y * p.y) + 2.0 * p2 * p.x * p.y;
                p = DVec2::new((xd - dx) / radial, (yd - dy) / radial);
            }
        }
        let d = self.camera.rotation().transpose() * DVec3::new(p.x, p.y, 1.0);
        d.normalize().as_vec3()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use travatar_core::rig::stage;

    #[test]
    fn scaling_keeps_the_field_of_view_and_the_centre() {
        for cam in stage::cameras() {
            let s = scale_camera(&cam, 256);
            assert_eq!(s.width.max(s.height), 256);
            let fov = |c: &Camera| {
                (
                    (c.width as f64 / 2.0 / c.k[0][0]).atan(),
                    (c.height as f64 / 2.0 / c.k[1][1]).atan(),
                )
            };
            let (a, b) = (fov(&cam), fov(&s));
            assert!((a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9);
            // The stage centre projects to the same relative image position.
            let p = cam.project(DVec3::ZERO).unwrap();
            let q = s.project(DVec3::ZERO).unwrap();
            let rel = |p: DVec2, c: &Camera| {
                ((p.x + 0.5) / c.width as f64, (p.y + 0.5) / c.height as f64)
            };
            let (ra, rb) = (rel(p, &cam), rel(q, &s));
            assert!((ra.0 - rb.0).abs() < 1e-9 && (ra.1 - rb.1).abs() < 1e-9);
            // Fast projection agrees with the core's.
            let v = View::new(s.clone());
            let x = DVec3::new(40.0, -30.0, 60.0);
            let (pf, _) = v.project(x.as_vec3(), 1.0).unwrap();
            let pd = s.project(x).unwrap();
            assert!((pf.as_dvec2() - pd).length() < 1e-2, "{pf} {pd}");
            // And the ray through a pixel goes back through the point.
            let d = v.ray(pd.x, pd.y).as_dvec3();
            let to = (x - s.centre()).normalize();
            assert!(d.dot(to) > 1.0 - 1e-6);
        }
    }
}
