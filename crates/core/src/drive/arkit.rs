//! The 52 ARKit face blendshapes and the 9 head and eye rotation channels,
//! named and ordered as Live Link Face writes them in its recorded CSV
//! header (see the project's `notes/formats.md`; checked against a public
//! recording, whose header lists `JawRight,JawLeft` and
//! `MouthRight,MouthLeft` in this order).
//!
//! This is the order of [`super::BlendshapeFrame::weights`]. It is *not*
//! the index order of Unreal's `EARFaceBlendShape` enum, which the UDP
//! packets use (`JawLeft` before `JawRight`, `MouthLeft` before
//! `MouthRight`): [`super::livelink_udp`] maps its channels by name.
//!
//! ARKit and MediaPipe spell the same names in camelCase (`jawOpen`); every
//! lookup here is ASCII case-insensitive.

/// Number of ARKit blendshapes.
pub const COUNT: usize = 52;

/// The 52 ARKit blendshape names, Live Link Face CSV order (PascalCase, as
/// the app writes them).
pub const NAMES: [&str; COUNT] = [
    "EyeBlinkLeft",
    "EyeLookDownLeft",
    "EyeLookInLeft",
    "EyeLookOutLeft",
    "EyeLookUpLeft",
    "EyeSquintLeft",
    "EyeWideLeft",
    "EyeBlinkRight",
    "EyeLookDownRight",
    "EyeLookInRight",
    "EyeLookOutRight",
    "EyeLookUpRight",
    "EyeSquintRight",
    "EyeWideRight",
    "JawForward",
    "JawRight",
    "JawLeft",
    "JawOpen",
    "MouthClose",
    "MouthFunnel",
    "MouthPucker",
    "MouthRight",
    "MouthLeft",
    "MouthSmileLeft",
    "MouthSmileRight",
    "MouthFrownLeft",
    "MouthFrownRight",
    "MouthDimpleLeft",
    "MouthDimpleRight",
    "MouthStretchLeft",
    "MouthStretchRight",
    "MouthRollLower",
    "MouthRollUpper",
    "MouthShrugLower",
    "MouthShrugUpper",
    "MouthPressLeft",
    "MouthPressRight",
    "MouthLowerDownLeft",
    "MouthLowerDownRight",
    "MouthUpperUpLeft",
    "MouthUpperUpRight",
    "BrowDownLeft",
    "BrowDownRight",
    "BrowInnerUp",
    "BrowOuterUpLeft",
    "BrowOuterUpRight",
    "CheekPuff",
    "CheekSquintLeft",
    "CheekSquintRight",
    "NoseSneerLeft",
    "NoseSneerRight",
    "TongueOut",
];

/// Head rotation channels (radians), in the order of
/// [`super::BlendshapeFrame::head`]: yaw, pitch, roll.
pub const HEAD_NAMES: [&str; 3] = ["HeadYaw", "HeadPitch", "HeadRoll"];

/// Eye rotation channels (radians), in the order of
/// [`super::BlendshapeFrame::eyes`]: left eye yaw, pitch, roll, then the
/// right eye's.
pub const EYE_NAMES: [[&str; 3]; 2] = [
    ["LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll"],
    ["RightEyeYaw", "RightEyePitch", "RightEyeRoll"],
];

/// Index of a blendshape in [`NAMES`] (ASCII case-insensitive:
/// `jawOpen`, `JawOpen` and `JAWOPEN` all give 17).
pub fn index(name: &str) -> Option<usize> {
    NAMES.iter().position(|n| n.eq_ignore_ascii_case(name))
}

/// Index of a head rotation channel in [`HEAD_NAMES`] (case-insensitive).
pub fn head_index(name: &str) -> Option<usize> {
    HEAD_NAMES.iter().position(|n| n.eq_ignore_ascii_case(name))
}

/// `(eye, axis)` of an eye rotation channel in [`EYE_NAMES`]
/// (case-insensitive): eye 0 is the left, axis 0 yaw, 1 pitch, 2 roll.
pub fn eye_index(name: &str) -> Option<(usize, usize)> {
    EYE_NAMES.iter().enumerate().find_map(|(e, axes)| {
        axes.iter()
            .position(|n| n.eq_ignore_ascii_case(name))
            .map(|a| (e, a))
    })
}
