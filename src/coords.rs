//! Every conversion between the project's conventions and Bevy's, in one
//! place.
//!
//! # Spaces
//!
//! - **Core world** (`travatar_core`, data files): millimetres, y up,
//!   right-handed, stage centre at the origin, the subject facing +z.
//! - **Model space**: the avatar's normalised space, `x_model = x_mm / volradius`
//!   (256 mm by default), posed into the core world by the head pose:
//!   `x_world_mm = R_head (volradius x_model) + t_head`.
//! - **Bevy world**: metres, y up, right-handed. The core world already has
//!   y up, is right-handed and has the face on +z, so Bevy world = core world
//!   scaled by `1 / 1000` ([`MM_TO_M`]): no axis changes.
//!
//! An avatar entity's `GlobalTransform` is its head pose in metres
//! ([`head_pose_transform`]); the plugin appends the scale `volradius / 1000`
//! ([`world_from_model`]), so that
//! `x_bevy = GlobalTransform * (volradius / 1000 * x_model)`.
//!
//! # Cameras
//!
//! OpenCV cameras (`x_cam = R x_world + t`, x right, y down, z forward) become
//! Bevy cameras (x right, y up, looking down -z) by flipping the camera's y and
//! z axes: the Bevy camera's local axes in the world are the rows
//! `(r_0, -r_1, -r_2)` of `R`, and its position is the camera centre
//! `-R^T t` in metres ([`camera_transform`]). The intrinsics (focal lengths,
//! skew, principal point anywhere) become an [`OpenCvProjection`], a custom
//! Bevy projection with infinite reverse-z like Bevy's own perspective. OpenCV
//! puts pixel `(i, j)`'s centre at `(i, j)`; Bevy's at `(i + 0.5, j + 0.5)`, so
//! the projection adds half a pixel: a Bevy camera built by
//! [`opencv_camera`] samples exactly the rays of
//! [`travatar_core::raymarch::camera_rays`]. Lens distortion is not modelled
//! by a projection matrix (it is ignored here).

use bevy::camera::{CameraProjection, Projection, SubCameraView};
use bevy::math::{Affine3A, DMat3, DVec3, Mat3, Mat4, Quat, Vec3, Vec3A, Vec4};
use bevy::transform::components::{GlobalTransform, Transform};
use travatar_core::raymarch::HeadPose;
use travatar_core::rig::Camera as RigCamera;

/// Millimetres to metres.
pub const MM_TO_M: f32 = 1.0 / 1000.0;

/// The near plane of cameras built by [`opencv_camera`], metres.
pub const DEFAULT_NEAR_M: f32 = 0.01;

/// A head pose (core world, millimetres) as a Bevy [`Transform`] (metres).
/// The volradius scale is not part of it: the plugin adds it.
pub fn head_pose_transform(pose: &HeadPose) -> Transform {
    Transform {
        translation: pose.translation * MM_TO_M,
        rotation: Quat::from_mat3(&pose.rotation).normalize(),
        scale: Vec3::ONE,
    }
}

/// Bevy world (metres) from model space: the entity's transform composed
/// with the scale `volradius / 1000`.
pub fn world_from_model(transform: &GlobalTransform, volradius_mm: f32) -> Affine3A {
    transform.affine() * Affine3A::from_scale(Vec3::splat(volradius_mm * MM_TO_M))
}

/// A point of the core world (millimetres) in the Bevy world (metres).
pub fn mm_to_bevy(p_mm: Vec3) -> Vec3 {
    p_mm * MM_TO_M
}

/// The Bevy camera transform of an OpenCV camera: at the camera centre (m),
/// local axes `(r_0, -r_1, -r_2)` (flip y and z).
pub fn camera_transform(camera: &RigCamera) -> Transform {
    let r = &camera.r;
    let row = |i: usize| DVec3::new(r[i][0], r[i][1], r[i][2]);
    let rot = DMat3::from_cols(row(0), -row(1), -row(2));
    let centre = camera.centre();
    Transform {
        translation: (centre * MM_TO_M as f64).as_vec3(),
        rotation: Quat::from_mat3(&rot.as_mat3()).normalize(),
        scale: Vec3::ONE,
    }
}

/// A pinhole projection with OpenCV intrinsics `K` of a `width x height`
/// image: infinite reverse-z (depth = near / distance), the NDC x of pixel
/// coordinate `u` (OpenCV, centre of pixel `i` at `u = i`) being
/// `2 (u + 0.5) / width - 1`, and y up. The mapping is in NDC, so a render
/// target of another size sees the same picture, resampled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OpenCvProjection {
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Skew `K[0][1]`.
    pub skew: f32,
    /// Principal point x (OpenCV pixels).
    pub cx: f32,
    /// Principal point y (OpenCV pixels).
    pub cy: f32,
    /// Calibrated image width.
    pub width: f32,
    /// Calibrated image height.
    pub height: f32,
    /// Near plane, metres.
    pub near: f32,
    /// Far plane for culling and shadow cascades, metres.
    pub far: f32,
}

impl OpenCvProjection {
    /// The intrinsics of a rig camera.
    pub fn from_rig(camera: &RigCamera) -> Self {
        let k = &camera.k;
        OpenCvProjection {
            fx: k[0][0] as f32,
            fy: k[1][1] as f32,
            skew: k[0][1] as f32,
            cx: k[0][2] as f32,
            cy: k[1][2] as f32,
            width: camera.width as f32,
            height: camera.height as f32,
            near: DEFAULT_NEAR_M,
            far: 1000.0,
        }
    }

    fn matrix(&self) -> Mat4 {
        let (fx, fy, s, cx, cy) = (self.fx, self.fy, self.skew, self.cx, self.cy);
        let (w, h) = (self.width, self.height);
        // Bevy view (x right, y up, -z forward) = OpenCV (x, -y, -z); with
        // clip_w = -z: ndc_x = (2 (u + 0.5) / w - 1), ndc_y = 1 - 2 (v + 0.5) / h.
        Mat4::from_cols(
            Vec4::new(2.0 * fx / w, 0.0, 0.0, 0.0),
            Vec4::new(-2.0 * s / w, 2.0 * fy / h, 0.0, 0.0),
            Vec4::new(
                1.0 - 2.0 * (cx + 0.5) / w,
                -1.0 + 2.0 * (cy + 0.5) / h,
                0.0,
                -1.0,
            ),
            Vec4::new(0.0, 0.0, self.near, 0.0),
        )
    }
}

impl CameraProjection for OpenCvProjection {
    fn get_clip_from_view(&self) -> Mat4 {
        self.matrix()
    }

    fn get_clip_from_view_for_sub(&self, sub: &SubCameraView) -> Mat4 {
        // Rescale K to the full size, then crop: shift the principal point.
        let (fw, fh) = (sub.full_size.x as f32, sub.full_size.y as f32);
        let (sx, sy) = (fw / self.width, fh / self.height);
        OpenCvProjection {
            fx: self.fx * sx,
            fy: self.fy * sy,
            skew: self.skew * sx,
            cx: (self.cx + 0.5) * sx - 0.5 - sub.offset.x,
            cy: (self.cy + 0.5) * sy - 0.5 - sub.offset.y,
            width: sub.size.x as f32,
            height: sub.size.y as f32,
            ..*self
        }
        .matrix()
    }

    fn update(&mut self, _width: f32, _height: f32) {
        // The intrinsics are fixed by the calibration; the mapping is to NDC.
    }

    fn far(&self) -> f32 {
        self.far
    }

    fn get_frustum_corners(&self, z_near: f32, z_far: f32) -> [Vec3A; 8] {
        let m = self.get_clip_from_view();
        // clip_x = a x + b y + c z, clip_y = d y + e z, clip_w = -z.
        let (a, b, c) = (m.x_axis.x, m.y_axis.x, m.z_axis.x);
        let (d, e) = (m.y_axis.y, m.z_axis.y);
        let at = |nx: f32, ny: f32, z: f32| {
            let y = (ny * -z - e * z) / d;
            let x = (nx * -z - b * y - c * z) / a;
            Vec3A::new(x, y, z)
        };
        // Bottom right, top right, top left, bottom left; near then far.
        [
            at(1.0, -1.0, z_near),
            at(1.0, 1.0, z_near),
            at(-1.0, 1.0, z_near),
            at(-1.0, -1.0, z_near),
            at(1.0, -1.0, z_far),
            at(1.0, 1.0, z_far),
            at(-1.0, 1.0, z_far),
            at(-1.0, -1.0, z_far),
        ]
    }
}

/// The Bevy camera (transform and projection) that sees what the OpenCV rig
/// camera sees; render it at `camera.width x camera.height` for a
/// pixel-for-pixel match with the reference marcher.
pub fn opencv_camera(camera: &RigCamera) -> (Transform, Projection) {
    (
        camera_transform(camera),
        Projection::custom(OpenCvProjection::from_rig(camera)),
    )
}

/// The OpenCV rotation (world -> camera) of a Bevy camera transform: the
/// inverse of [`camera_transform`]'s axis flip.
pub fn opencv_rotation(transform: &Transform) -> Mat3 {
    let m = Mat3::from_quat(transform.rotation);
    Mat3::from_cols(m.x_axis, -m.y_axis, -m.z_axis).transpose()
}

#[cfg(test)]
mod tests {
    use super::*;
    use travatar_core::raymarch::{look_at, pixel_ray};

    fn cam() -> RigCamera {
        let mut c = look_at(
            "t",
            64,
            48,
            150.0,
            DVec3::new(300.0, 200.0, 900.0),
            DVec3::new(0.0, 20.0, 0.0),
            DVec3::Y,
        );
        c.k[0][2] = 30.2; // an off-centre principal point
        c.k[1][2] = 25.7;
        c.k[0][1] = 0.4;
        c
    }

    /// A Bevy pixel centre projects to the same world ray as the OpenCV one.
    #[test]
    fn bevy_camera_sees_the_opencv_rays() {
        let c = cam();
        let (t, p) = opencv_camera(&c);
        let clip_from_view = match &p {
            Projection::Custom(c) => c.get_clip_from_view(),
            _ => unreachable!(),
        };
        let view_from_clip = clip_from_view.inverse();
        let world_from_view = t.to_matrix();
        for (i, j) in [(0u32, 0u32), (63, 47), (10, 30), (31, 24)] {
            let ndc_x = (i as f32 + 0.5) / 64.0 * 2.0 - 1.0;
            let ndc_y = 1.0 - (j as f32 + 0.5) / 48.0 * 2.0;
            let pv = view_from_clip * Vec4::new(ndc_x, ndc_y, 1.0, 1.0);
            let pw = world_from_view.transform_point3(pv.truncate() / pv.w);
            let dir = (pw - t.translation).normalize();
            let r = pixel_ray(&c, i as f64, j as f64);
            assert!(
                (dir - r.direction.normalize()).length() < 1e-5,
                "{i},{j}: {dir} vs {}",
                r.direction
            );
            assert!((t.translation - r.origin * MM_TO_M).length() < 1e-6);
        }
        // Depth is near / distance along the view axis (reverse-z).
        let pv = clip_from_view * Vec4::new(0.0, 0.0, -2.0, 1.0);
        assert!((pv.z / pv.w - DEFAULT_NEAR_M / 2.0).abs() < 1e-7);
        assert!(opencv_rotation(&t).abs_diff_eq(c.rotation().as_mat3(), 1e-5));
    }

    #[test]
    fn head_pose_maps_model_points_like_the_core() {
        let pose = HeadPose {
            rotation: Mat3::from_rotation_y(0.4) * Mat3::from_rotation_x(-0.2),
            translation: Vec3::new(12.0, -40.0, 30.0),
        };
        let t = head_pose_transform(&pose);
        let a = world_from_model(&GlobalTransform::from(t), 256.0);
        let x = Vec3::new(0.3, -0.5, 0.7);
        let core = pose.rotation * (256.0 * x) + pose.translation;
        assert!((a.transform_point3(x) - mm_to_bevy(core)).length() < 1e-6);
    }

    #[test]
    fn a_full_sub_view_is_the_whole_projection() {
        let p = OpenCvProjection::from_rig(&cam());
        let sub = SubCameraView {
            full_size: bevy::math::UVec2::new(128, 96),
            offset: bevy::math::Vec2::ZERO,
            size: bevy::math::UVec2::new(128, 96),
        };
        let a = p.get_clip_from_view_for_sub(&sub);
        assert!(
            a.abs_diff_eq(p.get_clip_from_view(), 1e-6),
            "{a} vs {}",
            p.get_clip_from_view()
        );
    }

    #[test]
    fn frustum_corners_project_to_the_ndc_corners() {
        let p = OpenCvProjection::from_rig(&cam());
        let m = p.get_clip_from_view();
        let c = p.get_frustum_corners(-0.5, -3.0);
        let want = [(1.0, -1.0), (1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0)];
        for (k, v) in c.iter().enumerate() {
            let q = m * Vec4::from((Vec3::from(*v), 1.0));
            let (x, y) = want[k % 4];
            assert!((q.x / q.w - x).abs() < 1e-5 && (q.y / q.w - y).abs() < 1e-5);
        }
    }
}
