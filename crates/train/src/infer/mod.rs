//! Inference with a trained model, shared by `eval`, `export`, `expression`
//! and the trainer's previews and view directions:
//!
//! - [`renderer`]: a view of the model through the reference marcher
//!   ([`Renderer`], [`ViewLight`], [`view_direction`]);
//! - [`view`]: decoded primitives composed, marched and formed into the
//!   recorded image ([`Stage`], [`Decoded`], [`Pose`], [`Rendered`]), shared
//!   with the scoring of packages;
//! - [`images`]: the ground truth in a camera's units ([`target_units`]) and
//!   the background plates ([`plate`]);
//! - [`placement`]: the model's place in the capture and the dataset's
//!   head poses relative to the first frame ([`Placement`]);
//! - [`encode`]: a frame's expression code ([`encode_frame`]);
//! - [`frames`]: frames spread over a dataset ([`spread`]).

pub mod encode;
pub mod frames;
pub mod images;
pub mod placement;
pub mod renderer;
pub mod view;

pub use encode::encode_frame;
pub use frames::spread;
pub use images::{grey_to_rgb, plate, target_units};
pub use placement::Placement;
pub use renderer::{Renderer, ViewLight, view_direction};
pub use view::{Decoded, Look, Pose, Rendered, Stage};
