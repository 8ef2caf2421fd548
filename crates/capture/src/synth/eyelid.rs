//! Eyelids that close over the painted eyes.
//!
//! The eyes are painted on the bust's one surface, so moving its vertices
//! alone (the `eyeBlink*` blendshapes) only squashes the painted iris: the
//! eye never disappears, and a face tracker sees no blink. A real lid is skin
//! that slides over the eye. Here every texel of an eye opening records when
//! a lid covers it: the upper lid comes down from the opening's top edge and
//! the lower lid up from its bottom, and they meet on the closure line, a
//! little below the eye's centre (where the blendshape closes the eye to a
//! slit). At closure `w` (the side's `eyeBlink` weight) a texel is
//! - open eye while the lid's edge has not reached it,
//! - the lash line for the first millimetre behind the edge (darker on the
//!   upper lid),
//! - lid skin (the skin painted without the eye) beyond that.
//!
//! The texel's distance behind the edge is `(w - cover_at) * span` mm, with
//! `cover_at` the closure at which the edge reaches it and `span` the way the
//! edge travels (mm) from its open position to a little past the closure
//! line (the lid's soft edge, which lies behind its front: an open eye is
//! exactly its paint, a shut one all lid).

use super::head::landmarks;
use super::noise::smoothstep;
use glam::Vec3;

/// Half the width of an eye opening (mm, rest pose).
const HALF_WIDTH: f32 = 12.5;

/// Where the closure line lies, as a fraction of the opening's half-height
/// below its centre (`EYE_L.y - 2.5` mm at the centre, the blendshape's lid
/// line).
const CLOSURE: f32 = 0.43;

/// Width (mm) of a lid's soft edge, behind its front.
const SOFT_EDGE: f32 = 0.6;

/// Colour of the lash line.
const LASH: [f32; 3] = [0.03, 0.02, 0.02];

/// A point's place in an eye opening (rest pose, mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Opening {
    /// 0 for the subject's left eye (`+x`), 1 for the right.
    pub side: usize,
    /// Horizontal offset from the eye's centre (towards the ear is `+`).
    pub ex: f32,
    /// Vertical offset from the eye's centre (up is `+`).
    pub ey: f32,
    /// Half-height of the opening at `ex`.
    pub half_h: f32,
}

impl Opening {
    /// The opening `p` lies in (within the painting's soft edge), if any.
    pub fn at(p: Vec3) -> Option<Opening> {
        let e = landmarks::EYE_L;
        let (ex, ey) = (p.x.abs() - e.x, p.y - e.y);
        if ex.abs() >= HALF_WIDTH || smoothstep(45.0, 65.0, p.z) <= 0.0 {
            return None;
        }
        let t = ex / HALF_WIDTH;
        let half_h = 5.8 * (1.0 - t * t).sqrt() * (1.0 - 0.15 * t);
        (ey.abs() < half_h + 0.4).then_some(Opening {
            side: usize::from(p.x < 0.0),
            ex,
            ey,
            half_h,
        })
    }

    /// The lid that covers this point as the eye closes. Each lid's edge
    /// travels from the opening's edge to [`SOFT_EDGE`] past the closure
    /// line, so that a shut eye is covered up to the line itself.
    fn cover(&self) -> (bool, f32, f32) {
        let top = self.half_h + 0.4;
        let line = -CLOSURE * self.half_h;
        if self.ey >= line {
            let span = top - line + SOFT_EDGE;
            (true, (top - self.ey) / span, span)
        } else {
            let span = line + SOFT_EDGE + top;
            (false, (self.ey + top) / span, span)
        }
    }
}

/// One texel of an eye opening: which lid covers it, when, and the skin
/// under the eye's paint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LidTexel {
    /// 0 for the subject's left eye, 1 for the right.
    pub side: usize,
    /// Whether the upper lid covers it (else the lower).
    pub upper: bool,
    /// The closure (`eyeBlink` weight) at which the lid's edge reaches it.
    pub cover_at: f32,
    /// How far (mm) the lid's edge travels from open to closed.
    pub span: f32,
    /// Linear albedo of the lid's skin here.
    pub skin: [f32; 3],
    /// Specular albedo of the lid's skin here.
    pub skin_specular: f32,
}

impl LidTexel {
    /// The texel at `opening`, with the lid skin's reflectance.
    pub fn new(opening: &Opening, skin: [f32; 3], skin_specular: f32) -> LidTexel {
        let (upper, cover_at, span) = opening.cover();
        LidTexel {
            side: opening.side,
            upper,
            cover_at,
            span,
            skin,
            skin_specular,
        }
    }

    /// (albedo, specular) at closure `w`, given the open eye's.
    pub fn shade(&self, w: f32, eye: [f32; 3], eye_specular: f32) -> ([f32; 3], f32) {
        let behind = (w - self.cover_at) * self.span;
        if behind <= 0.0 {
            return (eye, eye_specular);
        }
        // The lid's soft edge lies behind it, so an open eye is exactly its
        // paint.
        let covered = smoothstep(0.0, SOFT_EDGE, behind);
        let (width, dark) = if self.upper { (1.0, 0.9) } else { (0.6, 0.5) };
        let lash = dark * smoothstep(width + 0.3, width - 0.3, behind);
        let lid: [f32; 3] = std::array::from_fn(|c| self.skin[c] + (LASH[c] - self.skin[c]) * lash);
        let albedo = std::array::from_fn(|c| eye[c] + (lid[c] - eye[c]) * covered);
        let specular = eye_specular + (self.skin_specular - eye_specular) * covered;
        (albedo, specular)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn texel(ey: f32) -> LidTexel {
        let e = landmarks::EYE_L;
        let o = Opening::at(Vec3::new(e.x, e.y + ey, e.z)).expect("in the opening");
        LidTexel::new(&o, [0.5, 0.3, 0.2], 0.04)
    }

    const EYE: [f32; 3] = [0.7, 0.64, 0.6];

    #[test]
    fn an_open_eye_is_untouched_and_a_closed_one_is_skin() {
        // Up to the opening's soft edge (half_h + 0.4 = 6.2 at the centre).
        for ey in [-6.15, -5.5, -3.0, -1.0, 0.0, 2.0, 5.5, 6.15] {
            let t = texel(ey);
            assert_eq!(t.shade(0.0, EYE, 0.25), (EYE, 0.25), "ey {ey}");
            let (a, s) = t.shade(1.0, EYE, 0.25);
            // Skin or lash, never the eye's paint, once closed.
            assert!(
                a[0] <= 0.5 + 1e-6 && (s - 0.04).abs() < 1e-6,
                "ey {ey}: {a:?} {s}"
            );
        }
    }

    #[test]
    fn the_upper_lid_comes_down_from_the_top() {
        // Half closed: the top of the opening is covered, its bottom is not.
        assert!(texel(5.0).shade(0.5, EYE, 0.25).0[0] < 0.55);
        assert_eq!(texel(-0.5).shade(0.5, EYE, 0.25).0, EYE);
        assert_eq!(texel(-5.0).shade(0.2, EYE, 0.25).0, EYE);
        let upper = texel(3.0);
        let lower = texel(-4.0);
        assert!(upper.upper && !lower.upper);
        assert!(upper.cover_at < 1.0 && lower.cover_at < 1.0);
    }

    #[test]
    fn the_sides_are_told_apart_and_the_cheek_has_no_lid() {
        let e = landmarks::EYE_L;
        assert_eq!(Opening::at(e).unwrap().side, 0);
        assert_eq!(Opening::at(Vec3::new(-e.x, e.y, e.z)).unwrap().side, 1);
        assert_eq!(Opening::at(Vec3::new(55.0, -20.0, 60.0)), None);
        assert_eq!(Opening::at(e + Vec3::new(0.0, 8.0, 0.0)), None);
    }
}
