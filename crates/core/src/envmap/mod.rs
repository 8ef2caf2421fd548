//! Environment lighting: lat-long environment maps turned into the rig's light
//! vector, as the paper's appendix does.
//!
//! The map convention is fixed for the whole project (see [`direction`]): pixel
//! `(i, j)` of a `W x H` map has `u = (i + 0.5) / W`, `v = (j + 0.5) / H`,
//! `phi = 2 pi u - pi`, `theta = pi v` and world direction (y up)
//! `(sin theta sin phi, cos theta, -sin theta cos phi)`: the top row is straight
//! up and the centre of the map is -z.
//!
//! A light's *cell* is the set of directions nearer (by angle) to the light's
//! direction from the stage centre than to any other light's: a spherical
//! Voronoi cell. Each light gets the solid-angle-weighted mean radiance of its
//! cell, per colour channel ([`CellTable::convert`]). The assignment of pixels
//! to cells is built once per (map size, rig, rotation, mode) as a
//! [`CellTable`] and reused, so a conversion is one pass over the pixels.

pub mod bank;
pub mod cache;
pub mod cells_png;
pub mod direction;
mod equirect;
pub mod read;
pub mod sh;
pub mod table;

pub use bank::EnvLightBank;
pub use cache::TableCache;
pub use read::{EnvMap, LoadReport, MAX_MAP_HEIGHT, MAX_MAP_WIDTH};

/// Most lights a rig may have for environment lighting ([`CellTable::build`],
/// `travatar-capture lights`): eight times the project's 356-light stage.
/// Larger rigs are refused with this limit in the message rather than
/// drawing cells for hours.
pub const MAX_LIGHTS: usize = 4096;
pub use table::{CellMode, CellTable};

use serde::{Deserialize, Serialize};

/// A light vector per colour channel: one linear intensity per rig light, in
/// rig order, for each of red, green and blue. Serialises as
/// `{"r": [...], "g": [...], "b": [...]}`, the output of
/// `travatar-capture lights`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LightVector {
    /// Red intensities, rig order.
    pub r: Vec<f32>,
    /// Green intensities, rig order.
    pub g: Vec<f32>,
    /// Blue intensities, rig order.
    pub b: Vec<f32>,
}

impl LightVector {
    /// Number of lights.
    pub fn len(&self) -> usize {
        self.r.len()
    }

    /// True when there are no lights.
    pub fn is_empty(&self) -> bool {
        self.r.is_empty()
    }

    /// Channel `c` (0 red, 1 green, 2 blue).
    pub fn channel(&self, c: usize) -> &[f32] {
        match c {
            0 => &self.r,
            1 => &self.g,
            _ => &self.b,
        }
    }
}
