//! A rotated square region of an image (MediaPipe's normalised rect, in
//! pixels): what a model sees of a frame, and the map from the model's
//! normalised crop coordinates back to the image.

use glam::Vec2;

/// A square of `side` pixels centred at `centre`, turned by `rotation`
/// radians (counter-clockwise as seen on screen, image y down: a positive
/// rotation turns the crop's x axis from image +x towards image -y).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Roi {
    /// Centre, image pixels.
    pub centre: Vec2,
    /// Side, image pixels.
    pub side: f32,
    /// Rotation, radians.
    pub rotation: f32,
}

impl Roi {
    /// The axis-aligned square that letterboxes a `width x height` image
    /// (its longer side, centred): how the detector sees a whole frame.
    pub fn letterbox(width: u32, height: u32) -> Roi {
        Roi {
            centre: Vec2::new(width as f32, height as f32) * 0.5,
            side: width.max(height) as f32,
            rotation: 0.0,
        }
    }

    /// The crop's axes in the image: x (right in the crop) and y (down).
    fn axes(&self) -> (Vec2, Vec2) {
        let (s, c) = self.rotation.sin_cos();
        (Vec2::new(c, -s), Vec2::new(s, c))
    }

    /// The image point of crop coordinates `p` (`0..1` across the crop,
    /// y down).
    pub fn to_image(&self, p: Vec2) -> Vec2 {
        let (ax, ay) = self.axes();
        self.centre + (ax * (p.x - 0.5) + ay * (p.y - 0.5)) * self.side
    }

    /// The crop coordinates of image point `q` (inverse of
    /// [`Roi::to_image`]).
    pub fn from_image(&self, q: Vec2) -> Vec2 {
        let (ax, ay) = self.axes();
        let d = (q - self.centre) / self.side.max(f32::MIN_POSITIVE);
        Vec2::new(d.dot(ax) + 0.5, d.dot(ay) + 0.5)
    }

    /// True when every number is finite and the side positive.
    pub fn is_valid(&self) -> bool {
        self.centre.is_finite()
            && self.side.is_finite()
            && self.side > 0.0
            && self.rotation.is_finite()
    }
}

/// The rotation (counter-clockwise on screen, [`Roi`]'s convention) that
/// makes the line from `a` to `b` (image pixels) the crop's x axis.
pub fn line_rotation(a: Vec2, b: Vec2) -> f32 {
    let d = b - a;
    (-d.y).atan2(d.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_and_image_coordinates_round_trip() {
        let r = Roi {
            centre: Vec2::new(100.0, 80.0),
            side: 50.0,
            rotation: 0.4,
        };
        for p in [Vec2::ZERO, Vec2::new(0.3, 0.9), Vec2::ONE] {
            assert!((r.from_image(r.to_image(p)) - p).length() < 1e-5);
        }
        assert_eq!(r.to_image(Vec2::splat(0.5)), r.centre);
        // Unturned: the crop's top-left corner.
        let l = Roi::letterbox(640, 480);
        assert_eq!(l.to_image(Vec2::ZERO), Vec2::new(0.0, -80.0));
        // Turned a quarter: the crop's x axis points up the image.
        let q = Roi {
            rotation: std::f32::consts::FRAC_PI_2,
            ..r
        };
        let right = q.to_image(Vec2::new(1.0, 0.5)) - q.centre;
        assert!((right - Vec2::new(0.0, -25.0)).length() < 1e-4, "{right}");
    }
}
