//! ARKit-named expression weights from head-aligned landmarks
//! ([`crate::pose::head_aligned`]: x to the face's left, y up, units of the
//! outer eye corners' distance), each one geometric measure compared with
//! the same measure on the user's neutral face ([`Neutral`], averaged over a
//! few seconds of calibration).
//!
//! | weight | measure | 1.0 at |
//! |---|---|---|
//! | `EyeBlinkLeft/Right` | lid gap (upper to lower lid, the mean of the middle three pairs) over the eye's width | 40 % of the neutral gap |
//! | `JawOpen` | the mean of the chin's drop (nose tip to chin, vertical) and the lips' inner gap opening | 0.15 over neutral |
//! | `MouthClose` | jaw opening left over once the lips' own gap is taken off (lips pressed while the jaw drops) | 0.45 |
//! | `MouthSmileLeft/Right` | mouth corner rise plus half its outward move | 0.12 |
//! | `MouthPucker` | mouth width (corner to corner) lost | 30 % of neutral |
//! | `MouthFunnel` | pucker times the lips' gap opening (0.1 = full) | both full |
//! | `BrowInnerUp` | inner brow ends' rise over the inner eye corners (mean of both) | 0.10 |
//! | `BrowDownLeft/Right` | brow middle's fall over the inner eye corner | 0.06 |
//! | `CheekPuff` | cheek-to-cheek width gained | 6 % of neutral |
//!
//! The constants were set by hand from the measures' typical ranges; each
//! weight is clamped to `0..1`. Eye gaze, tongue and the rest of ARKit's 52
//! stay 0: the landmarks do not show them reliably.

use crate::mesh;
use glam::Vec3;
use travatar_core::drive::arkit;

/// The raw measures of one face (see the module docs), before neutral.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Measures {
    /// Left lid gap over eye width.
    pub eye_left: f32,
    /// Right lid gap over eye width.
    pub eye_right: f32,
    /// Nose tip above chin.
    pub jaw: f32,
    /// Upper inner lip above lower inner lip.
    pub lips: f32,
    /// Left mouth corner (x, y).
    pub corner_left: [f32; 2],
    /// Right mouth corner (x, y).
    pub corner_right: [f32; 2],
    /// Corner to corner.
    pub mouth_width: f32,
    /// Inner brow ends over inner eye corners, mean of both sides.
    pub brow_inner: f32,
    /// Left brow middle over left inner eye corner.
    pub brow_left: f32,
    /// Right brow middle over right inner eye corner.
    pub brow_right: f32,
    /// Cheek to cheek.
    pub cheeks: f32,
}

impl Measures {
    /// The measures of head-aligned landmarks `a` ([`mesh::COUNT`]).
    pub fn of(a: &[Vec3]) -> Measures {
        let gap = |up: [usize; 3], low: [usize; 3], c0: usize, c1: usize| {
            let lids: f32 = up.iter().zip(&low).map(|(&u, &l)| a[u].y - a[l].y).sum();
            lids / 3.0 / (a[c0] - a[c1]).length().max(1e-6)
        };
        let xy = |i: usize| [a[i].x, a[i].y];
        Measures {
            eye_left: gap(
                mesh::LEFT_EYE_UPPER_LID,
                mesh::LEFT_EYE_LOWER_LID,
                mesh::LEFT_EYE_OUTER,
                mesh::LEFT_EYE_INNER,
            ),
            eye_right: gap(
                mesh::RIGHT_EYE_UPPER_LID,
                mesh::RIGHT_EYE_LOWER_LID,
                mesh::RIGHT_EYE_OUTER,
                mesh::RIGHT_EYE_INNER,
            ),
            jaw: a[mesh::NOSE_TIP].y - a[mesh::CHIN].y,
            lips: a[mesh::UPPER_LIP_INNER].y - a[mesh::LOWER_LIP_INNER].y,
            corner_left: xy(mesh::MOUTH_LEFT),
            corner_right: xy(mesh::MOUTH_RIGHT),
            mouth_width: (a[mesh::MOUTH_LEFT] - a[mesh::MOUTH_RIGHT]).length(),
            brow_inner: 0.5
                * ((a[mesh::LEFT_BROW_INNER].y - a[mesh::LEFT_EYE_INNER].y)
                    + (a[mesh::RIGHT_BROW_INNER].y - a[mesh::RIGHT_EYE_INNER].y)),
            brow_left: a[mesh::LEFT_BROW_MID].y - a[mesh::LEFT_EYE_INNER].y,
            brow_right: a[mesh::RIGHT_BROW_MID].y - a[mesh::RIGHT_EYE_INNER].y,
            cheeks: (a[mesh::LEFT_CHEEK] - a[mesh::RIGHT_CHEEK]).length(),
        }
    }

    fn fields(&self) -> [f32; 13] {
        [
            self.eye_left,
            self.eye_right,
            self.jaw,
            self.lips,
            self.corner_left[0],
            self.corner_left[1],
            self.corner_right[0],
            self.corner_right[1],
            self.mouth_width,
            self.brow_inner,
            self.brow_left,
            self.brow_right,
            self.cheeks,
        ]
    }

    fn from_fields(f: [f32; 13]) -> Measures {
        Measures {
            eye_left: f[0],
            eye_right: f[1],
            jaw: f[2],
            lips: f[3],
            corner_left: [f[4], f[5]],
            corner_right: [f[6], f[7]],
            mouth_width: f[8],
            brow_inner: f[9],
            brow_left: f[10],
            brow_right: f[11],
            cheeks: f[12],
        }
    }
}

/// A user's neutral face: the mean of the measures of the calibration
/// frames.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Neutral {
    sum: [f64; 13],
    frames: u32,
}

impl Neutral {
    /// Adds one calibration frame's measures.
    pub fn add(&mut self, m: &Measures) {
        for (s, v) in self.sum.iter_mut().zip(m.fields()) {
            *s += v as f64;
        }
        self.frames += 1;
    }

    /// Calibration frames seen.
    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// The neutral measures (`None` before the first frame).
    pub fn measures(&self) -> Option<Measures> {
        (self.frames > 0)
            .then(|| Measures::from_fields(self.sum.map(|s| (s / self.frames as f64) as f32)))
    }
}

/// `v` over `full`, clamped to `0..1`.
fn ramp(v: f32, full: f32) -> f32 {
    (v / full).clamp(0.0, 1.0)
}

/// The ARKit weights ([`arkit::NAMES`] order) of measures `m` against the
/// neutral `n` (module docs); the weights the landmarks do not show are 0.
pub fn weights(m: &Measures, n: &Measures) -> [f32; arkit::COUNT] {
    let mut w = [0.0; arkit::COUNT];
    let mut set = |name: &str, v: f32| {
        if let Some(i) = arkit::index(name) {
            w[i] = if v.is_finite() { v } else { 0.0 };
        }
    };
    let blink = |open: f32, neutral: f32| ramp(1.0 - open / neutral.max(1e-6), 0.6);
    set("EyeBlinkLeft", blink(m.eye_left, n.eye_left));
    set("EyeBlinkRight", blink(m.eye_right, n.eye_right));
    let jaw_drop = m.jaw - n.jaw;
    // Two readings of one opening: the chin's drop (which the face mesh
    // also moves with the eyes and the head's turn) and the lips' gap
    // (which stays shut when the lips are pressed, MouthClose).
    let jaw = ramp(0.5 * ((m.lips - n.lips) + jaw_drop), 0.15);
    set("JawOpen", jaw);
    let lips = m.lips - n.lips;
    set("MouthClose", ramp(jaw_drop - lips.max(0.0), 0.45));
    let smile = |c: [f32; 2], c0: [f32; 2], out: f32| {
        ramp((c[1] - c0[1]) + 0.5 * out * (c[0] - c0[0]), 0.12)
    };
    set("MouthSmileLeft", smile(m.corner_left, n.corner_left, 1.0));
    set(
        "MouthSmileRight",
        smile(m.corner_right, n.corner_right, -1.0),
    );
    let pucker = ramp(n.mouth_width - m.mouth_width, 0.3 * n.mouth_width);
    set("MouthPucker", pucker);
    set("MouthFunnel", pucker * ramp(lips, 0.1));
    set("BrowInnerUp", ramp(m.brow_inner - n.brow_inner, 0.10));
    set("BrowDownLeft", ramp(n.brow_left - m.brow_left, 0.06));
    set("BrowDownRight", ramp(n.brow_right - m.brow_right, 0.06));
    set("CheekPuff", ramp(m.cheeks - n.cheeks, 0.06 * n.cheeks));
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A neutral face in the head frame: eyes 1 apart, lids 0.1 apart.
    fn neutral_face() -> Vec<Vec3> {
        let mut a = vec![Vec3::ZERO; mesh::COUNT];
        let mut put = |i: usize, x: f32, y: f32| a[i] = Vec3::new(x, y, 0.0);
        put(mesh::RIGHT_EYE_OUTER, -0.5, 0.0);
        put(mesh::RIGHT_EYE_INNER, -0.2, 0.0);
        for k in 0..3 {
            let x = -0.4 + 0.05 * k as f32;
            put(mesh::RIGHT_EYE_UPPER_LID[k], x, 0.05);
            put(mesh::RIGHT_EYE_LOWER_LID[k], x, -0.05);
            put(mesh::LEFT_EYE_UPPER_LID[k], -x, 0.05);
            put(mesh::LEFT_EYE_LOWER_LID[k], -x, -0.05);
        }
        put(mesh::LEFT_EYE_OUTER, 0.5, 0.0);
        put(mesh::LEFT_EYE_INNER, 0.2, 0.0);
        put(mesh::NOSE_TIP, 0.0, -0.45);
        put(mesh::CHIN, 0.0, -1.25);
        put(mesh::UPPER_LIP_INNER, 0.0, -0.8);
        put(mesh::LOWER_LIP_INNER, 0.0, -0.8);
        put(mesh::MOUTH_LEFT, 0.25, -0.8);
        put(mesh::MOUTH_RIGHT, -0.25, -0.8);
        put(mesh::LEFT_BROW_INNER, 0.15, 0.2);
        put(mesh::RIGHT_BROW_INNER, -0.15, 0.2);
        put(mesh::LEFT_BROW_MID, 0.35, 0.25);
        put(mesh::RIGHT_BROW_MID, -0.35, 0.25);
        put(mesh::LEFT_CHEEK, 0.75, -0.5);
        put(mesh::RIGHT_CHEEK, -0.75, -0.5);
        a
    }

    fn weight(w: &[f32; arkit::COUNT], name: &str) -> f32 {
        w[arkit::index(name).unwrap()]
    }

    #[test]
    fn the_neutral_face_weighs_nothing_and_each_motion_its_own_weight() {
        let face = neutral_face();
        let mut n = Neutral::default();
        n.add(&Measures::of(&face));
        n.add(&Measures::of(&face));
        let n = n.measures().unwrap();
        assert!(weights(&Measures::of(&face), &n).iter().all(|v| *v == 0.0));

        let mut blink = face.clone();
        for (u, l) in mesh::LEFT_EYE_UPPER_LID
            .iter()
            .zip(mesh::LEFT_EYE_LOWER_LID)
        {
            blink[*u].y = blink[l].y;
        }
        let w = weights(&Measures::of(&blink), &n);
        assert_eq!(weight(&w, "EyeBlinkLeft"), 1.0);
        assert_eq!(weight(&w, "EyeBlinkRight"), 0.0);

        let mut open = face.clone();
        open[mesh::CHIN].y -= 0.075;
        open[mesh::LOWER_LIP_INNER].y -= 0.075;
        let w = weights(&Measures::of(&open), &n);
        assert!((weight(&w, "JawOpen") - 0.5).abs() < 1e-5);
        assert!(weight(&w, "MouthClose") < 1e-5);
        // A wider jaw with the lips kept together: MouthClose, and half the
        // jaw's reading.
        open[mesh::CHIN].y -= 0.15;
        open[mesh::LOWER_LIP_INNER].y += 0.075;
        let w = weights(&Measures::of(&open), &n);
        assert!((weight(&w, "MouthClose") - 0.5).abs() < 1e-5);
        assert!((weight(&w, "JawOpen") - 0.75).abs() < 1e-5);

        let mut smile = face.clone();
        smile[mesh::MOUTH_LEFT] += Vec3::new(0.04, 0.04, 0.0);
        let w = weights(&Measures::of(&smile), &n);
        assert!((weight(&w, "MouthSmileLeft") - 0.5).abs() < 1e-4);
        assert_eq!(weight(&w, "MouthSmileRight"), 0.0);

        let mut brows = face.clone();
        brows[mesh::LEFT_BROW_MID].y -= 0.06;
        brows[mesh::LEFT_BROW_INNER].y += 0.1;
        brows[mesh::RIGHT_BROW_INNER].y += 0.1;
        let w = weights(&Measures::of(&brows), &n);
        assert_eq!(weight(&w, "BrowDownLeft"), 1.0);
        assert!((weight(&w, "BrowInnerUp") - 1.0).abs() < 1e-5);
    }
}
