//! The [`Avatar`] component and what drives its expression.

use crate::asset::AvatarPackage;
use bevy::prelude::*;

/// One entry of a package's expression bank.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BankEntry {
    /// By its unique name (`<segment>/<frame:06>` by default).
    Name(String),
    /// By its position in the bank.
    Index(usize),
}

/// Where an avatar's expression code comes from.
#[derive(Clone, Debug, PartialEq, Default)]
pub enum AvatarDrive {
    /// The zero code: the mean of the prior, a neutral-looking face.
    #[default]
    Neutral,
    /// An explicit code of `z_dim` values.
    ExpressionCode(Vec<f32>),
    /// An entry of the package's expression bank.
    Bank(BankEntry),
    /// Blendshape weights in the package's `expression.blendshapes` order
    /// (ARKit's names for Live Link;
    /// [`crate::drive::livelink::package_weights`] maps ARKit weights to it,
    /// a channel the source lacks being 0), run through `expression.onnx`.
    Blendshapes(Vec<f32>),
}

/// An avatar: put it on an entity with a `Transform` (the placement of the
/// head in the Bevy world, metres). The sub-plugins resolve its drive and
/// lighting and decode it every frame its inputs change, setting its
/// [`crate::AvatarPrimitives`]; each adds the components it keeps on the
/// entity as required components of `Avatar` when it is added.
#[derive(Component, Clone, Debug)]
#[require(Transform, Visibility)]
pub struct Avatar {
    /// The package.
    pub package: Handle<AvatarPackage>,
    /// The expression.
    pub drive: AvatarDrive,
    /// The head's pose relative to the entity (metres; its scale is
    /// ignored), e.g. from a face tracker. Applied to the decoded primitives;
    /// the view direction is taken in the head's frame.
    pub head_pose: Transform,
}

impl Avatar {
    /// An avatar of `package`, neutral, with the head at the entity's origin.
    pub fn new(package: Handle<AvatarPackage>) -> Self {
        Avatar {
            package,
            drive: AvatarDrive::Neutral,
            head_pose: Transform::IDENTITY,
        }
    }

    /// The same avatar with another drive.
    pub fn with_drive(mut self, drive: AvatarDrive) -> Self {
        self.drive = drive;
        self
    }
}
