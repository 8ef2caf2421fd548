//! The MediaPipe face mesh's landmarks this crate reads, by index (the
//! model's 468-point topology; "right" and "left" are the subject's).

/// Landmarks of the face mesh.
pub const COUNT: usize = 468;
/// Nose tip.
pub const NOSE_TIP: usize = 1;
/// Chin (lowest point of the jaw line).
pub const CHIN: usize = 152;
/// Right eye, outer corner.
pub const RIGHT_EYE_OUTER: usize = 33;
/// Right eye, inner corner.
pub const RIGHT_EYE_INNER: usize = 133;
/// Right eye, upper lid (middle).
pub const RIGHT_EYE_UPPER: usize = 159;
/// Right eye, lower lid (middle).
pub const RIGHT_EYE_LOWER: usize = 145;
/// Right eye, the upper lid's middle three points (outer to inner).
pub const RIGHT_EYE_UPPER_LID: [usize; 3] = [160, 159, 158];
/// Right eye, the lower lid's points below them.
pub const RIGHT_EYE_LOWER_LID: [usize; 3] = [144, 145, 153];
/// Left eye, outer corner.
pub const LEFT_EYE_OUTER: usize = 263;
/// Left eye, inner corner.
pub const LEFT_EYE_INNER: usize = 362;
/// Left eye, upper lid (middle).
pub const LEFT_EYE_UPPER: usize = 386;
/// Left eye, lower lid (middle).
pub const LEFT_EYE_LOWER: usize = 374;
/// Left eye, the upper lid's middle three points (outer to inner).
pub const LEFT_EYE_UPPER_LID: [usize; 3] = [387, 386, 385];
/// Left eye, the lower lid's points below them.
pub const LEFT_EYE_LOWER_LID: [usize; 3] = [373, 374, 380];
/// Upper lip, inner edge (middle).
pub const UPPER_LIP_INNER: usize = 13;
/// Lower lip, inner edge (middle).
pub const LOWER_LIP_INNER: usize = 14;
/// Right mouth corner.
pub const MOUTH_RIGHT: usize = 61;
/// Left mouth corner.
pub const MOUTH_LEFT: usize = 291;
/// Right eyebrow, inner end.
pub const RIGHT_BROW_INNER: usize = 107;
/// Right eyebrow, middle.
pub const RIGHT_BROW_MID: usize = 105;
/// Left eyebrow, inner end.
pub const LEFT_BROW_INNER: usize = 336;
/// Left eyebrow, middle.
pub const LEFT_BROW_MID: usize = 334;
/// Right cheek, at the face's edge.
pub const RIGHT_CHEEK: usize = 234;
/// Left cheek, at the face's edge.
pub const LEFT_CHEEK: usize = 454;
