//! The plugin's shared vocabulary, which every sub-plugin reads and none
//! owns: the [`Avatar`] component and its [`AvatarDrive`], the decoders'
//! resolved inputs ([`ExpressionInput`], [`ResolvedLight`]), the camera
//! avatars are decoded for ([`AvatarCamera`], [`main_camera`]), one decoded
//! frame ([`AvatarFrame`], [`AvatarPrimitives`]), a frame decoded on the
//! GPU ([`GpuDecodeRequest`], [`GpuDecodeReports`]) and the system sets the
//! sub-plugins run in ([`TravatarSystems`]).
//!
//! Feature modules (drive, lighting, decode, render) import from here and
//! never from each other, so each can be disabled or replaced alone.

mod camera;
mod component;
mod frame;
mod gpu_frame;
mod inputs;
mod systems;

pub use camera::{AvatarCamera, main_camera};
pub use component::{Avatar, AvatarDrive, BankEntry};
pub use frame::{AvatarFrame, AvatarPrimitives};
pub use gpu_frame::{
    DecodeCounts, GpuDecodeReport, GpuDecodeReports, GpuDecodeRequest, RenderAdapterKind,
};
pub use inputs::{DriveError, ExpressionInput, LightingError, ResolvedLight};
pub use systems::{TravatarSystems, configure_sets};
