//! Live Link Face's UDP packet (the app streams one per frame to port 11111
//! in Unreal's Live Link format).
//!
//! The layout is not published by Epic; it is taken from public
//! reverse-engineering work, read in source (not guessed):
//!
//! - think-biq/LLV, `src/llv/gesicht.py` (`FaceFrame._deserialize` /
//!   `_serialize`, `VERSION = 6`, `FACE_BLENDSHAPE_NAMES`), which cites the
//!   packet sizes in Unreal's `AppleARKitLiveLinkSource.cpp`; its
//!   `buchse.py`/`cli.py` send the frame bytes as one datagram, with no
//!   length prefix (the 4-byte size of `FaceFrame.encode` is only for its
//!   recording files).
//! - Cross-checked with PyLiveLinkFace (JimWest; fork Neill3d/PyLiveLinkFace),
//!   whose encoder writes the same bytes: a 4-byte little-endian `6` there is
//!   the version byte followed by the first 3 (zero) bytes of the device-id
//!   length, and its 37-byte `"$" + uuid` is the length's last byte (`'$'` is
//!   36) and the 36-byte UUID.
//!
//! All integers and floats are big-endian:
//!
//! | bytes | field |
//! |---|---|
//! | 1 | packet version, `u8` (6) |
//! | 4 + n | device id: `i32` byte length n, then n bytes UTF-8 (a UUID) |
//! | 4 + m | subject name: `i32` byte length m, then m bytes UTF-8 |
//! | 4 | frame number, `i32` (Unreal `FQualifiedFrameTime`: frame) |
//! | 4 | sub-frame, `f32` (fraction of a frame) |
//! | 4 | frame rate numerator, `i32` (e.g. 60) |
//! | 4 | frame rate denominator, `i32` (e.g. 1) |
//! | 1 | value count c, `u8` (61) |
//! | 4 c | values, `f32`, in Unreal's `EARFaceBlendShape` order ([`WIRE_NAMES`]) |
//!
//! The wire order is *not* [`super::arkit::NAMES`] (the CSV order):
//! `JawLeft, JawRight` and `MouthLeft, MouthRight` are swapped between the
//! two, so values are mapped by name. The decoder is strict: version 6, at
//! most 61 values, every value finite, string lengths within the packet, no
//! bytes left over; anything else is a [`PacketError`] (never a panic).

use super::BlendshapeFrame;
use super::arkit;

/// The packet version the app sends (LLV's `FaceFrame.VERSION`).
pub const PACKET_VERSION: u8 = 6;

/// Number of values in a full packet: 52 blendshapes, head yaw/pitch/roll,
/// left and right eye yaw/pitch/roll.
pub const WIRE_COUNT: usize = 61;

/// The 61 values' names in wire order: Unreal's `EARFaceBlendShape` enum, as
/// listed by LLV's `FACE_BLENDSHAPE_NAMES` (and PyLiveLinkFace's
/// `FaceBlendShape`).
pub const WIRE_NAMES: [&str; WIRE_COUNT] = [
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
    "JawLeft",
    "JawRight",
    "JawOpen",
    "MouthClose",
    "MouthFunnel",
    "MouthPucker",
    "MouthLeft",
    "MouthRight",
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
    "HeadYaw",
    "HeadPitch",
    "HeadRoll",
    "LeftEyeYaw",
    "LeftEyePitch",
    "LeftEyeRoll",
    "RightEyeYaw",
    "RightEyePitch",
    "RightEyeRoll",
];

/// Why a packet was rejected.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PacketError {
    /// The packet ends inside a field.
    #[error(
        "Live Link packet: truncated: {what} needs {need} byte(s) at offset {at}, the packet has {len}"
    )]
    Truncated {
        /// The field.
        what: &'static str,
        /// Its offset.
        at: usize,
        /// Bytes it needs.
        need: usize,
        /// Packet length.
        len: usize,
    },
    /// Not the version the app sends.
    #[error("Live Link packet: version {0}, expected {PACKET_VERSION}")]
    Version(u8),
    /// A string length that is negative or runs past the packet.
    #[error(
        "Live Link packet: {what}: length {length} is negative or longer than the {left} byte(s) left"
    )]
    StringLength {
        /// The field.
        what: &'static str,
        /// The length read.
        length: i32,
        /// Bytes left in the packet.
        left: usize,
    },
    /// More values than the 61 the format has.
    #[error("Live Link packet: {0} values, the format has at most {WIRE_COUNT}")]
    Count(usize),
    /// A value that is NaN or infinite.
    #[error("Live Link packet: value {index} ({name}) is not finite")]
    NotFinite {
        /// Wire index.
        index: usize,
        /// Its name.
        name: &'static str,
    },
    /// Bytes after the last value.
    #[error("Live Link packet: {0} byte(s) left over after the values")]
    Trailing(usize),
    /// A string too long for the `i32` length prefix (encoding only).
    #[error("Live Link packet: {0} is too long to encode")]
    TooLong(&'static str),
}

/// One decoded packet, fields as on the wire.
#[derive(Clone, Debug, PartialEq)]
pub struct LiveLinkPacket {
    /// Packet version ([`PACKET_VERSION`]).
    pub version: u8,
    /// The sending device's id (the app sends a UUID).
    pub device_id: String,
    /// The Live Link subject name (the app's setting, e.g. the phone's name).
    pub subject_name: String,
    /// Frame number of the frame time.
    pub frame_number: i32,
    /// Sub-frame (fraction of a frame).
    pub subframe: f32,
    /// Frame rate as `(numerator, denominator)`, frames per second.
    pub rate: (i32, i32),
    /// The values in wire order ([`WIRE_NAMES`]); the app sends 61.
    pub values: Vec<f32>,
}

struct Reader<'a> {
    data: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize, what: &'static str) -> Result<&[u8], PacketError> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.data.len());
        let Some(end) = end else {
            return Err(PacketError::Truncated {
                what,
                at: self.at,
                need: n,
                len: self.data.len(),
            });
        };
        let s = &self.data[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn bytes4(&mut self, what: &'static str) -> Result<[u8; 4], PacketError> {
        let s = self.take(4, what)?;
        Ok([s[0], s[1], s[2], s[3]])
    }

    fn string(&mut self, what: &'static str) -> Result<String, PacketError> {
        let length = i32::from_be_bytes(self.bytes4(what)?);
        let left = self.data.len() - self.at;
        if length < 0 || length as usize > left {
            return Err(PacketError::StringLength { what, length, left });
        }
        let s = self.take(length as usize, what)?;
        Ok(String::from_utf8_lossy(s).into_owned())
    }
}

impl LiveLinkPacket {
    /// Decodes one datagram (module docs); rejects anything malformed.
    pub fn decode(data: &[u8]) -> Result<LiveLinkPacket, PacketError> {
        let mut r = Reader { data, at: 0 };
        let version = r.take(1, "packet version")?[0];
        if version != PACKET_VERSION {
            return Err(PacketError::Version(version));
        }
        let device_id = r.string("device id")?;
        let subject_name = r.string("subject name")?;
        let frame_number = i32::from_be_bytes(r.bytes4("frame number")?);
        let subframe = f32::from_be_bytes(r.bytes4("sub-frame")?);
        let num = i32::from_be_bytes(r.bytes4("frame rate numerator")?);
        let den = i32::from_be_bytes(r.bytes4("frame rate denominator")?);
        let count = r.take(1, "value count")?[0] as usize;
        if count > WIRE_COUNT {
            return Err(PacketError::Count(count));
        }
        let mut values = Vec::with_capacity(count);
        for (index, &name) in WIRE_NAMES.iter().enumerate().take(count) {
            let v = f32::from_be_bytes(r.bytes4(name)?);
            if !v.is_finite() {
                return Err(PacketError::NotFinite { index, name });
            }
            values.push(v);
        }
        if r.at != data.len() {
            return Err(PacketError::Trailing(data.len() - r.at));
        }
        Ok(LiveLinkPacket {
            version,
            device_id,
            subject_name,
            frame_number,
            subframe: if subframe.is_finite() { subframe } else { 0.0 },
            rate: (num, den),
            values,
        })
    }

    /// Encodes the packet (the inverse of [`LiveLinkPacket::decode`]).
    pub fn encode(&self) -> Result<Vec<u8>, PacketError> {
        if self.values.len() > WIRE_COUNT {
            return Err(PacketError::Count(self.values.len()));
        }
        let mut out = Vec::with_capacity(
            1 + 8 + self.device_id.len() + self.subject_name.len() + 17 + 4 * self.values.len(),
        );
        out.push(self.version);
        for (s, what) in [
            (&self.device_id, "device id"),
            (&self.subject_name, "subject name"),
        ] {
            let n = i32::try_from(s.len()).map_err(|_| PacketError::TooLong(what))?;
            out.extend_from_slice(&n.to_be_bytes());
            out.extend_from_slice(s.as_bytes());
        }
        out.extend_from_slice(&self.frame_number.to_be_bytes());
        out.extend_from_slice(&self.subframe.to_be_bytes());
        out.extend_from_slice(&self.rate.0.to_be_bytes());
        out.extend_from_slice(&self.rate.1.to_be_bytes());
        out.push(self.values.len() as u8);
        for v in &self.values {
            out.extend_from_slice(&v.to_be_bytes());
        }
        Ok(out)
    }

    /// The frame rate in frames per second, where the packet has a usable
    /// one: `numerator / denominator`, or the numerator alone when the
    /// denominator is 0 (as PyLiveLinkFace writes for rates below 60).
    pub fn fps(&self) -> Option<f64> {
        let (n, d) = self.rate;
        match (n > 0, d) {
            (true, d) if d > 0 => Some(n as f64 / d as f64),
            (true, 0) => Some(n as f64),
            _ => None,
        }
    }

    /// The frame time in seconds, `(frame number + sub-frame) / fps`; 0
    /// without a usable rate.
    pub fn seconds(&self) -> f64 {
        self.fps().map_or(0.0, |fps| {
            (self.frame_number as f64 + self.subframe as f64) / fps
        })
    }

    /// The packet as a frame: blendshapes mapped by name into
    /// [`arkit::NAMES`] order; `head` when the packet has the head values
    /// (55 or more), `eyes` when it has any eye value (a missing one is 0);
    /// `time` from [`LiveLinkPacket::seconds`].
    pub fn to_frame(&self) -> BlendshapeFrame {
        let mut f = BlendshapeFrame {
            time: self.seconds(),
            head: (self.values.len() >= 55).then_some([0.0; 3]),
            eyes: (self.values.len() > 55).then_some([[0.0; 3]; 2]),
            ..BlendshapeFrame::default()
        };
        for (w, &v) in self.values.iter().enumerate() {
            match w {
                0..52 => f.weights[WIRE_TO_ARKIT[w]] = v,
                52..55 => f.head.as_mut().expect("55 values")[w - 52] = v,
                _ => f.eyes.as_mut().expect("over 55 values")[(w - 55) / 3][(w - 55) % 3] = v,
            }
        }
        f
    }

    /// A full (61-value) packet of `frame`: rotations it lacks are sent as
    /// 0; the frame time is `frame.time` at `rate` (frame number and
    /// sub-frame).
    pub fn from_frame(
        frame: &BlendshapeFrame,
        subject_name: &str,
        device_id: &str,
        rate: (i32, i32),
    ) -> LiveLinkPacket {
        let fps = if rate.0 > 0 && rate.1 > 0 {
            rate.0 as f64 / rate.1 as f64
        } else {
            60.0
        };
        let f = (frame.time * fps).max(0.0);
        let whole = f.floor();
        let head = frame.head.unwrap_or([0.0; 3]);
        let eyes = frame.eyes.unwrap_or([[0.0; 3]; 2]);
        let values = (0..WIRE_COUNT)
            .map(|w| match w {
                0..52 => frame.weights[WIRE_TO_ARKIT[w]],
                52..55 => head[w - 52],
                _ => eyes[(w - 55) / 3][(w - 55) % 3],
            })
            .collect();
        LiveLinkPacket {
            version: PACKET_VERSION,
            device_id: device_id.to_string(),
            subject_name: subject_name.to_string(),
            frame_number: whole.min(i32::MAX as f64) as i32,
            subframe: (f - whole) as f32,
            rate,
            values,
        }
    }
}

/// For each of the first 52 wire values, its index in [`arkit::NAMES`].
const WIRE_TO_ARKIT: [usize; arkit::COUNT] = wire_to_arkit();

const fn eq_ascii(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if !a[i].eq_ignore_ascii_case(&b[i]) {
            return false;
        }
        i += 1;
    }
    true
}

const fn wire_to_arkit() -> [usize; arkit::COUNT] {
    let mut out = [usize::MAX; arkit::COUNT];
    let mut w = 0;
    while w < arkit::COUNT {
        let mut i = 0;
        while i < arkit::COUNT {
            if eq_ascii(WIRE_NAMES[w], arkit::NAMES[i]) {
                out[w] = i;
            }
            i += 1;
        }
        assert!(out[w] != usize::MAX, "wire name not an ARKit name");
        w += 1;
    }
    out
}
