//! Engine-free core of travatar.
//!
//! Everything here is shared by the capture tool, the trainer and the Bevy
//! plugin, and knows neither Bevy nor burn. Units and axes follow the project's
//! conventions: data files are in millimetres with OpenCV cameras
//! (`x_cam = R x_world + t`), the world has y up, and the stage centre is the
//! origin.

pub mod config;
pub mod dataset;
pub mod drive;
pub mod envmap;
pub mod error;
pub mod imageio;
pub mod io;
pub mod mesh;
pub mod metrics;
pub mod names;
pub mod package;
pub mod pattern;
pub mod primitives;
pub mod raymarch;
pub mod rig;
pub mod scene;

pub use error::{Error, Result};
