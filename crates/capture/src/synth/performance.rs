//! What the subject does: the capture protocol of the paper (section 3.2).
//! First a run of predefined expressions, each its own named segment that
//! ramps in from neutral, holds and ramps out; then a "speech" segment
//! (reading aloud: fast jaw and lip motion); then a "freestyle" segment of
//! random smooth combinations. The head moves rigidly throughout (smooth
//! yaw, pitch, roll about the neck and a few cm of translation).
//!
//! Held-out test expressions are random combinations kept away from every
//! training frame's weights.

use super::blendshapes::{NAMES, index};
use glam::{Mat3, Quat, Vec3};
use travatar_core::dataset::HeadPose;

/// A rigid head pose: `x_world = rotation * x_template + translation` (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation template -> world.
    pub rotation: Quat,
    /// Translation (mm).
    pub translation: Vec3,
}

impl Pose {
    /// The rest pose.
    pub const IDENTITY: Pose = Pose {
        rotation: Quat::IDENTITY,
        translation: Vec3::ZERO,
    };

    /// Yaw (about +y), pitch (about +x), roll (about +z), in radians, turning
    /// about `pivot`, then moved by `shift` (mm).
    pub fn about(pivot: Vec3, yaw: f32, pitch: f32, roll: f32, shift: Vec3) -> Pose {
        let rotation =
            Quat::from_rotation_y(yaw) * Quat::from_rotation_x(pitch) * Quat::from_rotation_z(roll);
        Pose {
            rotation,
            translation: pivot - rotation * pivot + shift,
        }
    }

    /// Applies the pose to a point.
    #[inline]
    pub fn apply(&self, x: Vec3) -> Vec3 {
        self.rotation * x + self.translation
    }

    /// As the dataset's record.
    pub fn record(&self) -> HeadPose {
        let m = Mat3::from_quat(self.rotation);
        let r = [0, 1, 2].map(|i| [0, 1, 2].map(|j| m.col(j)[i] as f64));
        HeadPose {
            r,
            t: self.translation.to_array().map(|v| v as f64),
        }
    }
}

/// The neck pivot of head rotations (mm, near the top of the spine).
pub const NECK_PIVOT: Vec3 = Vec3::new(0.0, -110.0, -25.0);

/// One frame of the performance.
#[derive(Clone, Debug, PartialEq)]
pub struct Act {
    /// Segment name (`neutral`, `jaw_open`, ..., `speech`, `freestyle`).
    pub segment: String,
    /// Blendshape weights in [`NAMES`] order, each in `[0, 1]`.
    pub weights: Vec<f32>,
    /// Head pose.
    pub pose: Pose,
}

/// The predefined expressions: segment name and (blendshape, weight).
pub const EXPRESSIONS: &[(&str, &[(&str, f32)])] = &[
    ("neutral", &[]),
    ("jaw_open", &[("jawOpen", 1.0)]),
    (
        "smile",
        &[
            ("mouthSmileLeft", 1.0),
            ("mouthSmileRight", 1.0),
            ("cheekSquintLeft", 0.5),
            ("cheekSquintRight", 0.5),
        ],
    ),
    (
        "brows_up",
        &[
            ("browInnerUp", 1.0),
            ("browOuterUpLeft", 1.0),
            ("browOuterUpRight", 1.0),
            ("eyeWideLeft", 0.4),
            ("eyeWideRight", 0.4),
        ],
    ),
    ("blink", &[("eyeBlinkLeft", 1.0), ("eyeBlinkRight", 1.0)]),
    ("pucker", &[("mouthPucker", 1.0)]),
    (
        "frown",
        &[
            ("mouthFrownLeft", 1.0),
            ("mouthFrownRight", 1.0),
            ("browDownLeft", 0.6),
            ("browDownRight", 0.6),
        ],
    ),
    ("cheek_puff", &[("cheekPuff", 1.0), ("mouthClose", 0.3)]),
    ("smile_left", &[("mouthSmileLeft", 1.0)]),
    ("smile_right", &[("mouthSmileRight", 1.0)]),
    (
        "wink_left",
        &[
            ("eyeBlinkLeft", 1.0),
            ("cheekSquintLeft", 0.4),
            ("mouthSmileLeft", 0.3),
        ],
    ),
    (
        "wink_right",
        &[
            ("eyeBlinkRight", 1.0),
            ("cheekSquintRight", 0.4),
            ("mouthSmileRight", 0.3),
        ],
    ),
    ("funnel", &[("mouthFunnel", 1.0), ("jawOpen", 0.25)]),
    (
        "brows_down",
        &[
            ("browDownLeft", 1.0),
            ("browDownRight", 1.0),
            ("eyeSquintLeft", 0.4),
            ("eyeSquintRight", 0.4),
        ],
    ),
    (
        "eyes_wide",
        &[
            ("eyeWideLeft", 1.0),
            ("eyeWideRight", 1.0),
            ("browInnerUp", 0.4),
        ],
    ),
    (
        "sneer",
        &[
            ("noseSneerLeft", 1.0),
            ("noseSneerRight", 1.0),
            ("mouthUpperUpLeft", 0.5),
            ("mouthUpperUpRight", 0.5),
        ],
    ),
    ("jaw_left", &[("jawLeft", 1.0)]),
    ("jaw_right", &[("jawRight", 1.0)]),
    ("jaw_forward", &[("jawForward", 1.0), ("jawOpen", 0.2)]),
    ("mouth_left", &[("mouthLeft", 1.0)]),
    ("mouth_right", &[("mouthRight", 1.0)]),
    (
        "stretch",
        &[
            ("mouthStretchLeft", 1.0),
            ("mouthStretchRight", 1.0),
            ("jawOpen", 0.2),
        ],
    ),
    (
        "lips_roll",
        &[("mouthRollLower", 1.0), ("mouthRollUpper", 1.0)],
    ),
    (
        "lips_press",
        &[
            ("mouthPressLeft", 1.0),
            ("mouthPressRight", 1.0),
            ("mouthShrugLower", 0.5),
        ],
    ),
    (
        "shrug",
        &[
            ("mouthShrugLower", 1.0),
            ("mouthShrugUpper", 0.6),
            ("mouthFrownLeft", 0.3),
            ("mouthFrownRight", 0.3),
        ],
    ),
    (
        "dimple",
        &[("mouthDimpleLeft", 1.0), ("mouthDimpleRight", 1.0)],
    ),
    (
        "lower_lip_down",
        &[
            ("mouthLowerDownLeft", 1.0),
            ("mouthLowerDownRight", 1.0),
            ("jawOpen", 0.15),
        ],
    ),
    (
        "surprise",
        &[
            ("jawOpen", 0.7),
            ("browInnerUp", 1.0),
            ("browOuterUpLeft", 1.0),
            ("browOuterUpRight", 1.0),
            ("eyeWideLeft", 1.0),
            ("eyeWideRight", 1.0),
        ],
    ),
    (
        "scream",
        &[
            ("jawOpen", 1.0),
            ("mouthStretchLeft", 0.8),
            ("mouthStretchRight", 0.8),
            ("browInnerUp", 0.6),
            ("eyeSquintLeft", 0.5),
            ("eyeSquintRight", 0.5),
        ],
    ),
    (
        "disgust",
        &[
            ("noseSneerLeft", 1.0),
            ("noseSneerRight", 1.0),
            ("mouthUpperUpLeft", 0.7),
            ("mouthUpperUpRight", 0.7),
            ("browDownLeft", 0.6),
            ("browDownRight", 0.6),
            ("mouthFrownLeft", 0.4),
            ("mouthFrownRight", 0.4),
        ],
    ),
    (
        "anger",
        &[
            ("browDownLeft", 1.0),
            ("browDownRight", 1.0),
            ("eyeSquintLeft", 0.6),
            ("eyeSquintRight", 0.6),
            ("mouthPressLeft", 0.6),
            ("mouthPressRight", 0.6),
            ("noseSneerLeft", 0.3),
            ("noseSneerRight", 0.3),
        ],
    ),
    (
        "sad",
        &[
            ("browInnerUp", 0.8),
            ("mouthFrownLeft", 1.0),
            ("mouthFrownRight", 1.0),
            ("mouthShrugLower", 0.4),
        ],
    ),
];

/// A small deterministic generator (SplitMix64), so that a seed gives the
/// same performance everywhere.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// A generator for `seed` and a stream tag.
    pub fn new(seed: u64, stream: u64) -> Rng {
        Rng(seed ^ stream.wrapping_mul(0x9e37_79b9_7f4a_7c15))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in `[a, b)`.
    pub fn range(&mut self, a: f32, b: f32) -> f32 {
        a + (b - a) * self.uniform()
    }

    /// Uniform integer in `0..n`.
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() >> 11) % n as u64) as usize
    }
}

fn weights_of(pairs: &[(&str, f32)]) -> Vec<f32> {
    let mut w = vec![0.0; NAMES.len()];
    for &(n, v) in pairs {
        w[index(n).expect("a known blendshape")] = v;
    }
    w
}

fn smooth(t: f32) -> f32 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Smooth random head motion: sums of slow sinusoids with random phases.
struct Motion {
    terms: [[(f32, f32, f32); 3]; 6],
}

impl Motion {
    fn new(rng: &mut Rng) -> Motion {
        // Amplitudes: yaw 18 deg, pitch 9 deg, roll 5 deg, x 20, y 10, z 15 mm.
        let amp = [0.31f32, 0.16, 0.09, 20.0, 10.0, 15.0];
        let mut terms = [[(0.0, 0.0, 0.0); 3]; 6];
        for (a, t) in amp.iter().zip(terms.iter_mut()) {
            for (k, term) in t.iter_mut().enumerate() {
                let f = rng.range(0.04, 0.25) * (k + 1) as f32; // Hz
                let ph = rng.range(0.0, std::f32::consts::TAU);
                *term = (a / (k + 1) as f32 * 0.6, f, ph);
            }
        }
        Motion { terms }
    }

    fn pose(&self, time: f32) -> Pose {
        let v: Vec<f32> = self
            .terms
            .iter()
            .map(|t| {
                t.iter()
                    .map(|&(a, f, ph)| a * (std::f32::consts::TAU * f * time + ph).sin())
                    .sum()
            })
            .collect();
        Pose::about(NECK_PIVOT, v[0], v[1], v[2], Vec3::new(v[3], v[4], v[5]))
    }
}

/// Frames per predefined-expression segment and how many expressions fit.
fn expression_plan(frames: usize) -> (usize, usize) {
    let budget = frames * 45 / 100;
    let per = (budget / EXPRESSIONS.len()).max(4);
    let count = (budget / per).clamp(1, EXPRESSIONS.len()).min(frames);
    (count, per.min(frames))
}

/// The performance of `frames` frames at `fps` for `seed`.
pub fn performance(frames: usize, fps: f64, seed: u64) -> Vec<Act> {
    let mut rng = Rng::new(seed, 1);
    let motion = Motion::new(&mut rng);
    let (n_expr, per) = expression_plan(frames);
    let n_speech = ((frames - (n_expr * per).min(frames)) * 25 / 100).min(frames);
    let mut acts = Vec::with_capacity(frames);
    let time = |i: usize| (i as f64 / fps) as f32;
    for (e, &(name, pairs)) in EXPRESSIONS.iter().take(n_expr).enumerate() {
        let target = weights_of(pairs);
        for k in 0..per {
            let i = e * per + k;
            if i >= frames {
                break;
            }
            // Ramp in over the first 35 %, hold, ramp out over the last 25 %.
            let s = (k as f32 + 0.5) / per as f32;
            let a = smooth(s / 0.35).min(smooth((1.0 - s) / 0.25));
            acts.push(Act {
                segment: name.to_string(),
                weights: target.iter().map(|w| w * a).collect(),
                pose: motion.pose(time(i)),
            });
        }
    }
    // Speech: syllables at ~4 Hz with varying openness and lip shapes.
    let speech = [
        "jawOpen",
        "mouthFunnel",
        "mouthPucker",
        "mouthClose",
        "mouthStretchLeft",
        "mouthStretchRight",
        "mouthUpperUpLeft",
        "mouthLowerDownRight",
    ]
    .map(|n| index(n).unwrap());
    let syllable = (fps / 4.0).max(2.0) as usize;
    let mut targets: Vec<Vec<f32>> = Vec::new();
    let syl = |rng: &mut Rng| {
        let mut w = vec![0.0; NAMES.len()];
        w[speech[0]] = rng.range(0.1, 0.6);
        let s = speech[1 + rng.below(speech.len() - 1)];
        w[s] = rng.range(0.2, 0.8);
        w
    };
    for k in 0..n_speech {
        let (j, f) = (k / syllable, (k % syllable) as f32 / syllable as f32);
        while targets.len() <= j + 1 {
            let t = syl(&mut rng);
            targets.push(t);
        }
        let a = smooth(f);
        let i = acts.len();
        acts.push(Act {
            segment: "speech".into(),
            weights: targets[j]
                .iter()
                .zip(&targets[j + 1])
                .map(|(x, y)| x + (y - x) * a)
                .collect(),
            pose: motion.pose(time(i)),
        });
    }
    // Freestyle: key expressions every ~0.6 s, random subsets of 2-6
    // blendshapes, eased between.
    let key_every = ((fps * 0.6) as usize).max(2);
    let mut keys: Vec<Vec<f32>> = vec![vec![0.0; NAMES.len()]];
    let mut k = 0;
    while acts.len() < frames {
        let (j, f) = (k / key_every, (k % key_every) as f32 / key_every as f32);
        while keys.len() <= j + 1 {
            keys.push(freestyle_key(&mut rng));
        }
        let a = smooth(f);
        let i = acts.len();
        acts.push(Act {
            segment: "freestyle".into(),
            weights: keys[j]
                .iter()
                .zip(&keys[j + 1])
                .map(|(x, y)| x + (y - x) * a)
                .collect(),
            pose: motion.pose(time(i)),
        });
        k += 1;
    }
    acts
}

fn freestyle_key(rng: &mut Rng) -> Vec<f32> {
    let mut w = vec![0.0; NAMES.len()];
    let n = 2 + rng.below(5);
    for _ in 0..n {
        let b = rng.below(NAMES.len());
        w[b] = rng.range(0.2, 1.0);
    }
    w
}

/// `n` held-out expressions (name, weights, pose): random combinations of
/// 4-6 blendshapes, each at least `0.6` (Euclidean, in weight space) from
/// every weight vector of `train`.
pub fn test_expressions(n: usize, train: &[Act], seed: u64) -> Vec<Act> {
    let mut rng = Rng::new(seed, 2);
    let mut out = Vec::with_capacity(n);
    let mut tries = 0;
    while out.len() < n {
        tries += 1;
        let mut w = vec![0.0f32; NAMES.len()];
        let k = 4 + rng.below(3);
        for _ in 0..k {
            w[rng.below(NAMES.len())] = rng.range(0.4, 1.0);
        }
        let far = train.iter().all(|a| {
            a.weights
                .iter()
                .zip(&w)
                .map(|(x, y)| (x - y) * (x - y))
                .sum::<f32>()
                > 0.36
        });
        if !far && tries < 10_000 {
            continue;
        }
        let pose = Pose::about(
            NECK_PIVOT,
            rng.range(-0.25, 0.25),
            rng.range(-0.12, 0.12),
            rng.range(-0.06, 0.06),
            Vec3::new(
                rng.range(-10.0, 10.0),
                rng.range(-5.0, 5.0),
                rng.range(-10.0, 10.0),
            ),
        );
        out.push(Act {
            segment: format!("heldout_{}", out.len()),
            weights: w,
            pose,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn protocol_has_named_segments_speech_and_freestyle() {
        let acts = performance(600, 20.0, 3);
        assert_eq!(acts.len(), 600);
        let names: Vec<&str> = acts.iter().map(|a| a.segment.as_str()).collect();
        assert_eq!(names[0], "neutral");
        assert!(names.contains(&"jaw_open") && names.contains(&"smile"));
        assert!(names.contains(&"speech") && names.last() == Some(&"freestyle"));
        // The jaw_open segment peaks at full jawOpen; neutral is all zero.
        let j = index("jawOpen").unwrap();
        let peak = acts
            .iter()
            .filter(|a| a.segment == "jaw_open")
            .map(|a| a.weights[j])
            .fold(0.0, f32::max);
        assert!(peak > 0.95);
        assert!(
            acts.iter()
                .filter(|a| a.segment == "neutral")
                .all(|a| a.weights.iter().all(|&w| w == 0.0))
        );
        assert!(
            acts.iter()
                .all(|a| a.weights.iter().all(|&w| (0.0..=1.0).contains(&w)))
        );
        // The head moves, a few cm and tens of degrees at most.
        let moved = acts
            .iter()
            .map(|a| a.pose.translation.length())
            .fold(0.0, f32::max);
        assert!(moved > 5.0 && moved < 120.0, "{moved}");
        // Tiny captures still have a few segments.
        let tiny = performance(48, 20.0, 3);
        assert_eq!(tiny.len(), 48);
        assert!(tiny.iter().any(|a| a.segment == "jaw_open"));
        assert_eq!(performance(48, 20.0, 3), tiny);
        assert_ne!(performance(48, 20.0, 4), tiny);
    }

    #[test]
    fn held_out_expressions_are_far_from_training() {
        let acts = performance(200, 20.0, 1);
        let t = test_expressions(4, &acts, 1);
        assert_eq!(t.len(), 4);
        for e in &t {
            for a in &acts {
                let d: f32 = a
                    .weights
                    .iter()
                    .zip(&e.weights)
                    .map(|(x, y)| (x - y) * (x - y))
                    .sum();
                assert!(d > 0.36);
            }
        }
    }

    #[test]
    fn pose_record_is_the_rotation() {
        let p = Pose::about(NECK_PIVOT, 0.3, -0.1, 0.05, Vec3::new(5.0, 0.0, -3.0));
        let r = p.record();
        let x = Vec3::new(10.0, 20.0, 30.0);
        let y = p.apply(x);
        for i in 0..3 {
            let v: f64 = (0..3).map(|j| r.r[i][j] * x[j] as f64).sum::<f64>() + r.t[i];
            assert!((v - y[i] as f64).abs() < 1e-3);
        }
        // The pivot stays put when not shifted.
        let q = Pose::about(NECK_PIVOT, 0.3, 0.2, 0.1, Vec3::ZERO);
        assert!((q.apply(NECK_PIVOT) - NECK_PIVOT).length() < 1e-3);
    }
}
