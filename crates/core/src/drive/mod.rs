//! Driving an avatar with ARKit blendshapes, engine-free: one
//! [`BlendshapeFrame`] per instant, from a recorded Live Link Face CSV
//! ([`livelink_csv::CsvClip`]) or from the app's live UDP stream
//! ([`receiver::LiveLinkReceiver`], packets in [`livelink_udp`]).
//!
//! - [`arkit`]: the 52 ARKit names in Live Link Face CSV order, lookups.
//! - [`livelink_csv`]: the recorded CSV (parse, sample, write), and the
//!   converter from a dataset's `blendshapes.csv`.
//! - [`livelink_udp`]: the UDP packet (decode, encode).
//! - [`receiver`]: a thread that listens on a UDP port and keeps the newest
//!   frame.

pub mod arkit;
pub mod livelink_csv;
pub mod livelink_udp;
pub mod receiver;

pub use livelink_csv::{CsvClip, CsvOptions, Interpolation};
pub use livelink_udp::{LiveLinkPacket, PacketError};
pub use receiver::{DEFAULT_PORT, LiveLinkReceiver, ReceiverStats};

/// The face at one instant: 52 ARKit blendshape weights and, where the
/// source has them, head and eye rotations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlendshapeFrame {
    /// Weights (nominally 0..1) in [`arkit::NAMES`] order (Live Link Face
    /// CSV order). A channel the source lacks is 0.
    pub weights: [f32; arkit::COUNT],
    /// Head rotation `[yaw, pitch, roll]`, radians, as the source gives it
    /// (Live Link Face's `HeadYaw, HeadPitch, HeadRoll`); `None` where the
    /// source has no head channels.
    pub head: Option<[f32; 3]>,
    /// Eye rotations `[left, right]`, each `[yaw, pitch, roll]`, radians
    /// (`LeftEyeYaw, ..., RightEyeRoll`); `None` where the source has none.
    pub eyes: Option<[[f32; 3]; 2]>,
    /// Time in seconds: clip time for a sampled clip, the sender's frame
    /// time for a UDP packet.
    pub time: f64,
}

impl Default for BlendshapeFrame {
    fn default() -> Self {
        BlendshapeFrame {
            weights: [0.0; arkit::COUNT],
            head: None,
            eyes: None,
            time: 0.0,
        }
    }
}

impl BlendshapeFrame {
    /// The weight of a blendshape by name (case-insensitive); `None` for a
    /// name that is not one of the 52.
    pub fn weight(&self, name: &str) -> Option<f32> {
        arkit::index(name).map(|i| self.weights[i])
    }

    /// Sets a weight by name (case-insensitive); false (and nothing set)
    /// for a name that is not one of the 52.
    pub fn set_weight(&mut self, name: &str, value: f32) -> bool {
        match arkit::index(name) {
            Some(i) => {
                self.weights[i] = value;
                true
            }
            None => false,
        }
    }

    /// Swaps `MouthLeft` and `MouthRight`: some importers do this to undo a
    /// known Live Link Face quirk (the two come out mirrored). Not applied
    /// anywhere by default.
    pub fn swap_mouth_left_right(&mut self) {
        let l = arkit::index("MouthLeft").expect("ARKit name");
        let r = arkit::index("MouthRight").expect("ARKit name");
        self.weights.swap(l, r);
    }

    /// Linear blend `a + s (b - a)` of weights, rotations and time. A
    /// rotation present in only one of the two is taken from that one.
    /// Rotations blend per angle, which suits the small angles of a face
    /// (no wrap-around at +-pi).
    pub fn lerp(a: &BlendshapeFrame, b: &BlendshapeFrame, s: f32) -> BlendshapeFrame {
        let mix = |x: f32, y: f32| x + s * (y - x);
        let mix3 = |x: [f32; 3], y: [f32; 3]| [0, 1, 2].map(|k| mix(x[k], y[k]));
        let opt = |x: Option<[f32; 3]>, y: Option<[f32; 3]>| match (x, y) {
            (Some(x), Some(y)) => Some(mix3(x, y)),
            (x, y) => x.or(y),
        };
        BlendshapeFrame {
            weights: std::array::from_fn(|i| mix(a.weights[i], b.weights[i])),
            head: opt(a.head, b.head),
            eyes: match (a.eyes, b.eyes) {
                (Some(x), Some(y)) => Some([mix3(x[0], y[0]), mix3(x[1], y[1])]),
                (x, y) => x.or(y),
            },
            time: a.time + s as f64 * (b.time - a.time),
        }
    }
}
