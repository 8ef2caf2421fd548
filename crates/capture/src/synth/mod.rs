//! The synthetic light stage: `travatar-capture synth`.
//!
//! Without hardware, this is the capture that lets the trainer and the
//! plugin be built and tested honestly. It behaves like the paper's light
//! stage (section 3): the 356-light, 24-camera rig, a subject performing
//! predefined expressions then freestyle, group-light patterns over a known
//! base level from the core [`travatar_core::pattern::Planner`] (exactly the
//! schedule a stage would play), per-frame background plates of the empty
//! stage under the same patterns, and ground truth alongside (blendshape
//! weights, head poses, the template mesh with its blendshapes, test frames
//! of held-out expressions under environment maps).
//!
//! The parts, one job each:
//! - [`head`]: the procedural bust (closed mesh with UVs) and its landmarks;
//! - [`blendshapes`]: ARKit-named blendshapes as local displacement fields;
//! - [`texture`]: albedo, specular and shininess painted in space;
//! - [`eyelid`]: lids that slide over the painted eyes as they blink;
//! - [`performance`]: the protocol (segments, speech, freestyle), head motion
//!   and held-out expressions;
//! - [`lights`], [`shadow`], [`transport`]: emitters, per-light shadow maps
//!   (checked against the ray-cast [`bvh`]), per-vertex transport shaded by
//!   a light vector (exactly linear in it);
//! - [`camera`], [`raster`], [`wall`]: scaled cameras, the z-buffer
//!   rasteriser, the background wall's per-light basis;
//! - [`stage`]: all of it set up once, posing and shooting a frame;
//! - [`capture`]: a whole run written through the dataset writer;
//! - [`preset`], [`preview`], [`noise`]: sizes, contact sheets, noise.
//!
//! Two examples of the crate look at the stage from outside the tests:
//! `cargo run -p travatar-capture --example stage_timing` prints how long
//! each part takes (setup, transport, shading, rasterising, a shot) for the
//! tiny and small presets, and `cargo run -p travatar-capture --example
//! expression_sheet [OUT.png]` draws every predefined expression
//! (`target/expression_sheet.png` by default).

pub mod blendshapes;
pub mod bvh;
pub mod camera;
pub mod capture;
pub mod eyelid;
pub mod head;
pub mod lights;
pub mod noise;
pub mod performance;
pub mod preset;
pub mod preview;
pub mod raster;
pub mod shadow;
pub mod stage;
pub mod texture;
pub mod transport;
pub mod wall;

pub use capture::{Options, Summary, synthesise};
pub use preset::{Preset, SynthConfig};
pub use stage::{Posed, Shot, Stage};
