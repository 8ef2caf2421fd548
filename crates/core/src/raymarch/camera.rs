//! Camera rays: from OpenCV cameras (world millimetres) into the avatar's
//! normalised model space, and the slab test against the model cube.
//!
//! Pixel `(i, j)` (column `i`, row `j`, top row first) has its centre at
//! `(i, j)`: OpenCV's convention, in which calibrations (and the rig's `K`,
//! whose principal point of a centred camera is `((w - 1) / 2, (h - 1) / 2)`)
//! are expressed; [`Camera::project`](crate::rig::Camera::project) agrees. The pixel centre is undistorted with the camera's
//! OpenCV distortion `[k1, k2, p1, p2, k3]` (iteratively inverted, as
//! `cv::undistortPoints` does) so a rendered image lines up with the camera's
//! real, distorted image; with zero distortion this is the pinhole ray.

use super::HeadPose;
use crate::rig::Camera;
use glam::{DMat3, DVec3, Vec3};

/// A ray in world millimetres; `direction` need not be unit length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Start point (the camera centre for camera rays), mm.
    pub origin: Vec3,
    /// Direction (any positive length).
    pub direction: Vec3,
}

/// A ray in normalised model space with a unit direction; `t` is in model units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelRay {
    /// Start point in model units.
    pub origin: Vec3,
    /// Unit direction in model space.
    pub dir: Vec3,
}

/// Undistorts a normalised image point (OpenCV model), by fixed-point iteration.
fn undistort(xd: f64, yd: f64, d: &[f64; 5]) -> (f64, f64) {
    let [k1, k2, p1, p2, k3] = *d;
    if d.iter().all(|&v| v == 0.0) {
        return (xd, yd);
    }
    let (mut x, mut y) = (xd, yd);
    for _ in 0..50 {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let (nx, ny) = ((xd - dx) / radial, (yd - dy) / radial);
        let done = (nx - x).abs() + (ny - y).abs() < 1e-14;
        x = nx;
        y = ny;
        if done {
            break;
        }
    }
    (x, y)
}

/// The world ray through image point `(u, v)` (pixels; pixel `(i, j)`'s
/// centre is `(i, j)`), starting at the camera centre.
pub fn pixel_ray(camera: &Camera, u: f64, v: f64) -> Ray {
    let k = &camera.k;
    let yn = (v - k[1][2]) / k[1][1];
    let xn = (u - k[0][2] - k[0][1] * yn) / k[0][0];
    let (x, y) = undistort(xn, yn, &camera.dist);
    let r = camera.rotation();
    let dir = (r.transpose() * DVec3::new(x, y, 1.0)).normalize();
    Ray {
        origin: camera.centre().as_vec3(),
        direction: dir.as_vec3(),
    }
}

/// One ray per pixel centre, row-major (index `j * width + i`).
pub fn camera_rays(camera: &Camera) -> Vec<Ray> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut rays = Vec::with_capacity(w * h);
    for j in 0..h {
        for i in 0..w {
            rays.push(pixel_ray(camera, i as f64, j as f64));
        }
    }
    rays
}

/// An OpenCV camera at `eye` looking at `target`, with world `up` pointing up
/// in the image, focal length `focal_px` and the principal point at the image
/// centre; no distortion. For tests, demos and benchmarks.
pub fn look_at(
    name: &str,
    width: u32,
    height: u32,
    focal_px: f64,
    eye: DVec3,
    target: DVec3,
    up: DVec3,
) -> Camera {
    let f = (target - eye).normalize();
    let down = -(up - f * up.dot(f)).normalize();
    let right = down.cross(f);
    let r = DMat3::from_cols(right, down, f).transpose();
    let t = -(r * eye);
    let row = |v: DVec3| [v.x, v.y, v.z];
    Camera {
        name: name.to_string(),
        width,
        height,
        k: [
            [focal_px, 0.0, (width as f64 - 1.0) / 2.0],
            [0.0, focal_px, (height as f64 - 1.0) / 2.0],
            [0.0, 0.0, 1.0],
        ],
        dist: [0.0; 5],
        r: [row(right), row(down), row(f)],
        t: [t.x, t.y, t.z],
        mono: false,
    }
}

/// A world ray in model space: `x_model = R_head^T (x_world - t_head) / volradius`,
/// direction normalised, so the ray parameter is in model units.
pub fn to_model(ray: &Ray, pose: &HeadPose, volradius: f32) -> ModelRay {
    let rt = pose.rotation.transpose();
    ModelRay {
        origin: rt * (ray.origin - pose.translation) / volradius,
        dir: (rt * ray.direction).normalize(),
    }
}

/// Entry and exit `t` of the ray in the axis-aligned box `[lo, hi]` (slab
/// test), given `inv_dir = 1 / dir`; `None` when it misses or the interval is
/// empty. `t` may be negative (behind the origin).
#[inline]
pub fn slab(origin: Vec3, inv_dir: Vec3, lo: Vec3, hi: Vec3) -> Option<(f32, f32)> {
    let a = (lo - origin) * inv_dir;
    let b = (hi - origin) * inv_dir;
    let t0 = a.min(b).max_element();
    let t1 = a.max(b).min_element();
    (t0 <= t1).then_some((t0, t1))
}

/// `1 / dir` with zero components replaced by `±1e30`, so that [`slab`]
/// never multiplies zero by infinity.
#[inline]
pub fn safe_recip(dir: Vec3) -> Vec3 {
    let r = |d: f32| {
        if d.abs() < 1e-30 {
            1e30f32.copysign(d)
        } else {
            1.0 / d
        }
    };
    Vec3::new(r(dir.x), r(dir.y), r(dir.z))
}

/// Where the ray is inside the model cube `[-1, 1]^3`, clipped to `t >= 0`.
pub fn cube_bounds(ray: &ModelRay) -> Option<(f32, f32)> {
    let (t0, t1) = slab(
        ray.origin,
        safe_recip(ray.dir),
        Vec3::splat(-1.0),
        Vec3::ONE,
    )?;
    let t0 = t0.max(0.0);
    (t0 <= t1).then_some((t0, t1))
}
