//! Procedural blendshapes named after ARKit's 52 (camelCase, as ARKit and
//! MediaPipe spell them): local smooth displacement fields around the
//! landmarks of [`super::head::landmarks`], at full activation (weight 1).
//!
//! "Left" is the subject's left (`+x`); every `...Right` shape is the mirror
//! image of its `...Left`. The eye-gaze shapes (`eyeLook*`) and `tongueOut`
//! have no counterpart on a single-surface bust and are left out.

use super::head::landmarks::*;
use super::noise::{bump, bump3, smoothstep};
use glam::{Quat, Vec3};
use travatar_core::mesh::Mesh;

/// Names of the blendshapes, in the order they are stored as morph targets.
pub const NAMES: [&str; 43] = [
    "jawOpen",
    "jawForward",
    "jawLeft",
    "jawRight",
    "mouthClose",
    "mouthFunnel",
    "mouthPucker",
    "mouthLeft",
    "mouthRight",
    "mouthSmileLeft",
    "mouthSmileRight",
    "mouthFrownLeft",
    "mouthFrownRight",
    "mouthDimpleLeft",
    "mouthDimpleRight",
    "mouthStretchLeft",
    "mouthStretchRight",
    "mouthRollLower",
    "mouthRollUpper",
    "mouthShrugLower",
    "mouthShrugUpper",
    "mouthPressLeft",
    "mouthPressRight",
    "mouthLowerDownLeft",
    "mouthLowerDownRight",
    "mouthUpperUpLeft",
    "mouthUpperUpRight",
    "browDownLeft",
    "browDownRight",
    "browInnerUp",
    "browOuterUpLeft",
    "browOuterUpRight",
    "cheekPuff",
    "cheekSquintLeft",
    "cheekSquintRight",
    "noseSneerLeft",
    "noseSneerRight",
    "eyeBlinkLeft",
    "eyeBlinkRight",
    "eyeWideLeft",
    "eyeWideRight",
    "eyeSquintLeft",
    "eyeSquintRight",
];

/// Index of a blendshape by name (case-insensitive, as ARKit names are
/// matched across tools).
pub fn index(name: &str) -> Option<usize> {
    NAMES.iter().position(|n| n.eq_ignore_ascii_case(name))
}

const MIRROR: Vec3 = Vec3::new(-1.0, 1.0, 1.0);

/// Front of the face (0 behind the ears, 1 on the face).
fn front(p: Vec3) -> f32 {
    smoothstep(10.0, 50.0, p.z)
}

/// How much a point moves with the lower jaw: 1 below the mouth and along
/// the jaw line, 0 above it, on the back of the head and low on the neck.
pub fn jaw_weight(p: Vec3) -> f32 {
    let cut = MOUTH.y + (p.x.abs() - 18.0).max(0.0) * 0.9;
    smoothstep(cut + 1.5, cut - 4.0, p.y)
        * smoothstep(-15.0, 25.0, p.z)
        * smoothstep(-175.0, -130.0, p.y)
}

/// The lips region (both lips), 1 on the lips.
fn lips(p: Vec3) -> f32 {
    bump3(p, MOUTH, Vec3::new(30.0, 17.0, 40.0)) * front(p)
}

fn upper_lip(p: Vec3) -> f32 {
    lips(p) * smoothstep(MOUTH.y - 1.0, MOUTH.y + 2.0, p.y)
}

fn lower_lip(p: Vec3) -> f32 {
    lips(p) * smoothstep(MOUTH.y + 1.0, MOUTH.y - 2.0, p.y)
}

/// The left half of the mouth region, fading across the middle.
fn left_half(p: Vec3) -> f32 {
    smoothstep(-6.0, 10.0, p.x)
}

fn rotate_about(p: Vec3, pivot: Vec3, q: Quat) -> Vec3 {
    pivot + q * (p - pivot) - p
}

/// The jaw hinge axis's midpoint.
fn hinge() -> Vec3 {
    Vec3::new(0.0, JAW_HINGE_L.y, JAW_HINGE_L.z)
}

/// The displacement (mm) of rest point `p` for blendshape `name` at weight 1.
/// `...Right` shapes mirror their `...Left`.
pub fn field(name: &str, p: Vec3) -> Vec3 {
    if let Some(left) = name.strip_suffix("Right") {
        let l = format!("{left}Left");
        return field(&l, p * MIRROR) * MIRROR;
    }
    let corner = MOUTH_CORNER_L;
    let corner_w = |p: Vec3, r: f32| bump3(p, corner, Vec3::new(r, r, 30.0)) * front(p);
    match name {
        "jawOpen" => {
            let w = jaw_weight(p);
            let open = rotate_about(p, hinge(), Quat::from_rotation_x(0.32));
            // The stretched band between the lips folds in: a mouth cavity.
            let band = 4.0 * w * (1.0 - w) * bump((p.x / 24.0).powi(2)) * front(p);
            open * w + Vec3::new(0.0, -2.0, -16.0) * band
        }
        "jawForward" => Vec3::new(0.0, 0.0, 7.0) * jaw_weight(p),
        "jawLeft" => Vec3::new(7.0, 0.0, -1.0) * jaw_weight(p),
        "mouthClose" => {
            Vec3::new(0.0, -2.5, 0.5) * upper_lip(p) + Vec3::new(0.0, 3.5, 0.5) * lower_lip(p)
        }
        "mouthFunnel" => {
            let w = lips(p);
            let out = Vec3::new(0.0, (p.y - MOUTH.y) * 0.25, 7.0);
            out * w
        }
        "mouthPucker" => {
            let w = lips(p);
            Vec3::new(-(p.x) * 0.35, -(p.y - MOUTH.y) * 0.1, 9.0) * w
        }
        "mouthLeft" => Vec3::new(9.0, 0.0, -1.5) * lips(p),
        "mouthSmileLeft" => {
            Vec3::new(5.0, 7.0, -4.0) * corner_w(p, 18.0)
                + Vec3::new(1.0, 4.0, 2.0)
                    * bump3(
                        p,
                        CHEEK_L + Vec3::new(-4.0, 12.0, 4.0),
                        Vec3::new(16.0, 14.0, 30.0),
                    )
        }
        "mouthFrownLeft" => Vec3::new(1.0, -6.0, -1.0) * corner_w(p, 15.0),
        "mouthDimpleLeft" => Vec3::new(3.0, 0.0, -4.5) * corner_w(p, 12.0),
        "mouthStretchLeft" => Vec3::new(7.0, -3.5, -2.5) * corner_w(p, 17.0),
        "mouthRollLower" => Vec3::new(0.0, 1.5, -5.0) * lower_lip(p),
        "mouthRollUpper" => Vec3::new(0.0, -1.5, -5.0) * upper_lip(p),
        "mouthShrugLower" => {
            Vec3::new(0.0, 4.0, 2.0) * lower_lip(p)
                + Vec3::new(0.0, 3.0, 3.0) * bump3(p, CHIN, Vec3::new(22.0, 16.0, 30.0))
        }
        "mouthShrugUpper" => Vec3::new(0.0, 3.5, 1.5) * upper_lip(p),
        "mouthPressLeft" => {
            (Vec3::new(0.0, -2.5, -2.0) * upper_lip(p) + Vec3::new(0.0, 3.0, -2.0) * lower_lip(p))
                * left_half(p)
        }
        "mouthLowerDownLeft" => Vec3::new(0.0, -6.0, 0.5) * lower_lip(p) * left_half(p),
        "mouthUpperUpLeft" => Vec3::new(0.0, 6.0, 0.5) * upper_lip(p) * left_half(p),
        "browDownLeft" => {
            Vec3::new(-2.5, -5.0, 1.0) * bump3(p, BROW_L, Vec3::new(22.0, 12.0, 30.0)) * front(p)
        }
        "browInnerUp" => {
            let inner = BROW_L + Vec3::new(-17.0, 0.0, 2.0);
            let w = bump3(p, inner, Vec3::new(16.0, 14.0, 30.0))
                + bump3(p, inner * MIRROR, Vec3::new(16.0, 14.0, 30.0));
            Vec3::new(0.0, 6.0, 0.5) * w * front(p)
        }
        "browOuterUpLeft" => {
            let outer = BROW_L + Vec3::new(13.0, 1.0, -8.0);
            Vec3::new(0.0, 6.0, 0.0) * bump3(p, outer, Vec3::new(17.0, 14.0, 30.0)) * front(p)
        }
        "cheekPuff" => {
            let w = bump3(p, CHEEK_L, Vec3::new(22.0, 24.0, 40.0))
                + bump3(p, CHEEK_L * MIRROR, Vec3::new(22.0, 24.0, 40.0));
            let out = Vec3::new(p.x.signum() * 0.75, 0.0, 0.65);
            out * 10.0 * w
        }
        "cheekSquintLeft" => {
            let c = CHEEK_L + Vec3::new(-4.0, 28.0, 8.0);
            Vec3::new(0.0, 4.0, 1.0) * bump3(p, c, Vec3::new(17.0, 13.0, 30.0))
        }
        "noseSneerLeft" => {
            Vec3::new(0.5, 4.0, 0.5)
                * bump3(
                    p,
                    NOSTRIL_L + Vec3::new(-2.0, 9.0, 0.0),
                    Vec3::new(10.0, 14.0, 30.0),
                )
                + Vec3::new(0.0, -2.0, 0.0)
                    * bump3(
                        p,
                        BROW_L + Vec3::new(-17.0, 0.0, 2.0),
                        Vec3::new(12.0, 10.0, 30.0),
                    )
        }
        "eyeBlinkLeft" => {
            // The eye closes to a slit just below its centre: the upper lid
            // comes down most, the lower lid up a little.
            let w = bump3(p, EYE_L, Vec3::new(17.0, 13.0, 30.0)) * front(p);
            let lid = EYE_L.y - 2.5;
            let k = if p.y > lid { 0.85 } else { 0.5 };
            Vec3::new(0.0, (lid - p.y) * k, 1.0) * w
        }
        "eyeWideLeft" => {
            let w = bump3(p, EYE_L, Vec3::new(17.0, 13.0, 30.0)) * front(p);
            Vec3::new(0.0, (p.y - EYE_L.y) * 0.35, 0.5) * w
        }
        "eyeSquintLeft" => {
            let c = EYE_L + Vec3::new(0.0, -7.0, 2.0);
            Vec3::new(0.0, 3.0, 0.5) * bump3(p, c, Vec3::new(15.0, 8.0, 30.0)) * front(p)
        }
        _ => panic!("no procedural blendshape {name:?}"),
    }
}

/// Adds every blendshape of [`NAMES`] to `mesh` as a morph target (deltas
/// from its rest positions).
pub fn add_to(mesh: &mut Mesh) {
    for name in NAMES {
        let deltas = mesh.positions.iter().map(|&p| field(name, p)).collect();
        mesh.add_morph_target(name, deltas)
            .expect("one delta per vertex");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_arkit_and_unique() {
        let arkit = [
            "eyeBlinkLeft",
            "eyeLookDownLeft",
            "eyeLookInLeft",
            "eyeLookOutLeft",
            "eyeLookUpLeft",
            "eyeSquintLeft",
            "eyeWideLeft",
            "eyeBlinkRight",
            "eyeLookDownRight",
            "eyeLookInRight",
            "eyeLookOutRight",
            "eyeLookUpRight",
            "eyeSquintRight",
            "eyeWideRight",
            "jawForward",
            "jawRight",
            "jawLeft",
            "jawOpen",
            "mouthClose",
            "mouthFunnel",
            "mouthPucker",
            "mouthRight",
            "mouthLeft",
            "mouthSmileLeft",
            "mouthSmileRight",
            "mouthFrownLeft",
            "mouthFrownRight",
            "mouthDimpleLeft",
            "mouthDimpleRight",
            "mouthStretchLeft",
            "mouthStretchRight",
            "mouthRollLower",
            "mouthRollUpper",
            "mouthShrugLower",
            "mouthShrugUpper",
            "mouthPressLeft",
            "mouthPressRight",
            "mouthLowerDownLeft",
            "mouthLowerDownRight",
            "mouthUpperUpLeft",
            "mouthUpperUpRight",
            "browDownLeft",
            "browDownRight",
            "browInnerUp",
            "browOuterUpLeft",
            "browOuterUpRight",
            "cheekPuff",
            "cheekSquintLeft",
            "cheekSquintRight",
            "noseSneerLeft",
            "noseSneerRight",
            "tongueOut",
        ];
        assert_eq!(arkit.len(), 52);
        let mut seen = std::collections::HashSet::new();
        for n in NAMES {
            assert!(arkit.contains(&n), "{n} is not an ARKit name");
            assert!(seen.insert(n));
        }
        assert_eq!(index("JAWOPEN"), Some(0));
    }

    #[test]
    fn right_mirrors_left() {
        let p = MOUTH_CORNER_L * MIRROR + Vec3::new(1.0, 2.0, 0.0);
        let r = field("mouthSmileRight", p);
        let l = field("mouthSmileLeft", p * MIRROR);
        assert_eq!(r, l * MIRROR);
        assert!(r.y > 3.0 && r.x < -2.0, "{r}");
    }
}
