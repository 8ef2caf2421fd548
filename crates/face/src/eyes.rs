//! The eyes refined by MediaPipe's eye (iris) landmark model, as MediaPipe's
//! face mesh with `refine_landmarks` does: each eye is cropped from the frame
//! between its corners, the eye model finds its opening in the crop, and the
//! opening's 16 points replace the face mesh's 16 (x and y; the depth stays
//! the mesh's).
//!
//! The face mesh alone sees a small eye badly: its lids hardly follow a
//! blink when an eye is a dozen pixels wide. The eye model sees the eye at
//! 64x64 pixels.
//!
//! The crop is MediaPipe's `IrisLandmarkLandmarksToRoi`: centred between the
//! eye's two corners, turned along them, 2.3 times the corners' longer
//! axis-aligned extent, square. The model knows the subject's right eye
//! (image left); the left eye's crop is mirrored and so are its points.

use crate::FaceError;
use crate::frame::Frame;
use crate::mesh;
use crate::models::{EYE_SIZE, FaceModels};
use crate::roi::{Roi, line_rotation};
use glam::{Vec2, Vec3};

/// The crop's side over the corners' longer axis-aligned extent.
pub const EYE_ROI_SCALE: f32 = 2.3;

/// One eye as the eye model reads it.
#[derive(Clone, Copy, Debug)]
pub struct Eye {
    /// The crop's first and second corner (landmark indices, image left to
    /// right for an upright face).
    pub corners: [usize; 2],
    /// Whether the crop is mirrored for the model.
    pub mirrored: bool,
    /// The face mesh's landmarks of the opening, in the eye model's order
    /// (its corners at 0 and 8, the lower lid 1..8, the upper lid 9..16).
    pub ring: [usize; 16],
}

/// The subject's right eye (image left).
pub const RIGHT: Eye = Eye {
    corners: [mesh::RIGHT_EYE_OUTER, mesh::RIGHT_EYE_INNER],
    mirrored: false,
    ring: [
        33, 7, 163, 144, 145, 153, 154, 155, 133, 246, 161, 160, 159, 158, 157, 173,
    ],
};

/// The subject's left eye (image right), mirrored for the model.
pub const LEFT: Eye = Eye {
    corners: [mesh::LEFT_EYE_INNER, mesh::LEFT_EYE_OUTER],
    mirrored: true,
    ring: [
        263, 249, 390, 373, 374, 380, 381, 382, 362, 466, 388, 387, 386, 385, 384, 398,
    ],
};

/// The crop of `eye` in a frame whose face mesh is `landmarks` (image
/// pixels).
pub fn eye_roi(landmarks: &[Vec3], eye: &Eye) -> Roi {
    let a = landmarks[eye.corners[0]].truncate();
    let b = landmarks[eye.corners[1]].truncate();
    let d = b - a;
    Roi {
        centre: (a + b) * 0.5,
        side: EYE_ROI_SCALE * d.x.abs().max(d.y.abs()),
        rotation: line_rotation(a, b),
    }
}

/// `crop` (NHWC, `n x n`) mirrored left to right.
fn mirror(crop: &mut [f32], n: usize) {
    for row in crop.chunks_exact_mut(n * 3) {
        for u in 0..n / 2 {
            for c in 0..3 {
                row.swap(u * 3 + c, (n - 1 - u) * 3 + c);
            }
        }
    }
}

/// The opening of `eye` in `frame` (image pixels, in [`Eye::ring`]'s order),
/// read by the eye model from the crop that `landmarks` give; `None` where
/// that crop is degenerate (the corners on one point).
pub fn read_eye(
    models: &mut FaceModels,
    frame: &Frame,
    landmarks: &[Vec3],
    eye: &Eye,
) -> Result<Option<[Vec2; 16]>, FaceError> {
    let roi = eye_roi(landmarks, eye);
    if !roi.is_valid() {
        return Ok(None);
    }
    let mut crop = frame.crop(&roi, EYE_SIZE, [0.0, 1.0]);
    if eye.mirrored {
        mirror(&mut crop, EYE_SIZE as usize);
    }
    let contour = models.eye(crop)?.contour;
    let size = EYE_SIZE as f32;
    Ok(Some(std::array::from_fn(|j| {
        let (x, y) = (contour[j * 3] / size, contour[j * 3 + 1] / size);
        let x = if eye.mirrored { 1.0 - x } else { x };
        roi.to_image(Vec2::new(x, y))
    })))
}

/// `landmarks` with both eyes' openings replaced by what the eye model reads
/// (x and y; each point keeps the face mesh's depth). An eye whose crop is
/// degenerate keeps the mesh's opening.
pub fn refine_eyes(
    models: &mut FaceModels,
    frame: &Frame,
    landmarks: &mut [Vec3],
) -> Result<(), FaceError> {
    for eye in [RIGHT, LEFT] {
        if let Some(opening) = read_eye(models, frame, landmarks, &eye)? {
            for (&k, p) in eye.ring.iter().zip(opening) {
                landmarks[k] = p.extend(landmarks[k].z);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_eye_crop_is_centred_between_its_corners_and_turned_along_them() {
        let mut l = vec![Vec3::ZERO; mesh::COUNT];
        l[mesh::RIGHT_EYE_OUTER] = Vec3::new(100.0, 50.0, 0.0);
        l[mesh::RIGHT_EYE_INNER] = Vec3::new(120.0, 50.0, 0.0);
        let r = eye_roi(&l, &RIGHT);
        assert_eq!(r.centre, Vec2::new(110.0, 50.0));
        assert_eq!(r.side, 46.0);
        assert_eq!(r.rotation, 0.0);
        // The corners lie on the crop's horizontal midline, 0.5 +- 1/4.6.
        let a = r.from_image(Vec2::new(100.0, 50.0));
        assert!((a - Vec2::new(0.5 - 1.0 / 4.6, 0.5)).length() < 1e-6, "{a}");
        // A tilted eye turns its crop; corners in one point give none.
        l[mesh::RIGHT_EYE_INNER] = Vec3::new(120.0, 40.0, 0.0);
        let t = eye_roi(&l, &RIGHT);
        assert!((t.rotation - 0.5f32.atan()).abs() < 1e-6);
        let b = t.from_image(Vec2::new(120.0, 40.0));
        assert!((b.y - 0.5).abs() < 1e-6 && b.x > 0.5);
        l[mesh::RIGHT_EYE_INNER] = l[mesh::RIGHT_EYE_OUTER];
        assert!(!eye_roi(&l, &RIGHT).is_valid());
    }

    #[test]
    fn mirroring_swaps_columns_and_keeps_channels() {
        let n = 3;
        let mut c: Vec<f32> = (0..n * n * 3).map(|v| v as f32).collect();
        mirror(&mut c, n);
        // Row 0: pixels (0, 1, 2) become (2, 1, 0), each pixel's RGB intact.
        assert_eq!(&c[..9], &[6.0, 7.0, 8.0, 3.0, 4.0, 5.0, 0.0, 1.0, 2.0]);
    }

    #[test]
    fn the_rings_are_the_meshs_eye_openings() {
        use mesh::*;
        // (eye, outer, inner, upper lid, lower lid)
        for (eye, o, i, u, l) in [
            (
                RIGHT,
                RIGHT_EYE_OUTER,
                RIGHT_EYE_INNER,
                RIGHT_EYE_UPPER,
                RIGHT_EYE_LOWER,
            ),
            (
                LEFT,
                LEFT_EYE_OUTER,
                LEFT_EYE_INNER,
                LEFT_EYE_UPPER,
                LEFT_EYE_LOWER,
            ),
        ] {
            assert_eq!((eye.ring[0], eye.ring[8]), (o, i));
            assert_eq!((eye.ring[12], eye.ring[4]), (u, l));
            // The lids' middle pairs the blink measure reads.
            let lids = if eye.mirrored {
                (LEFT_EYE_UPPER_LID, LEFT_EYE_LOWER_LID)
            } else {
                (RIGHT_EYE_UPPER_LID, RIGHT_EYE_LOWER_LID)
            };
            assert_eq!(
                lids,
                (
                    [eye.ring[11], eye.ring[12], eye.ring[13]],
                    [eye.ring[3], eye.ring[4], eye.ring[5]]
                )
            );
        }
    }
}
