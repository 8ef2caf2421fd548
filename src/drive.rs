//! What drives an avatar: the [`Avatar`] component (model, drive, head
//! pose) and the [`AvatarDrivePlugin`], which turns each avatar's
//! [`AvatarDrive`] into the expression code the decoders take
//! ([`ExpressionInput`]).
//!
//! The drive is the neutral code, an explicit code, an entry of the
//! package's expression bank, or blendshape weights run through the
//! package's expression MLP (`expression.onnx`, blendshape weights -> `z`,
//! one ONNX Runtime session per loaded package, [`AvatarModel::expression`];
//! a few microseconds: run in place, in [`resolve_drive`], once per change of
//! the drive). An avatar whose drive cannot be resolved (no expression model
//! in the package, a code of the wrong length, ...) reports an error once
//! and is not decoded; the app keeps running.
//!
//! Sources that write the drive every frame (a recorded Live Link Face
//! clip, the app's live UDP stream, a webcam) are in [`livelink`] (and
//! `webcam`, behind the `webcam` feature): they set
//! [`AvatarDrive::Blendshapes`] in the package's blendshape order.

pub mod livelink;
#[cfg(feature = "webcam")]
pub mod webcam;

use crate::asset::AvatarModel;
use crate::lighting::AvatarLighting;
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
    /// (ARKit's names for Live Link; [`livelink::package_weights`] maps
    /// ARKit weights to it, a channel the source lacks being 0), run
    /// through `expression.onnx`.
    Blendshapes(Vec<f32>),
}

/// An avatar: put it on an entity with a `Transform` (the placement of the
/// head in the Bevy world, metres). The decoding plugin decodes it every
/// frame its inputs change and sets its [`crate::AvatarPrimitives`].
#[derive(Component, Clone, Debug)]
#[require(Transform, Visibility, AvatarLighting)]
pub struct Avatar {
    /// The package.
    pub model: Handle<AvatarModel>,
    /// The expression.
    pub drive: AvatarDrive,
    /// The head's pose relative to the entity (metres; its scale is
    /// ignored), e.g. from a face tracker. Applied to the decoded primitives;
    /// the view direction is taken in the head's frame.
    pub head_pose: Transform,
}

impl Avatar {
    /// An avatar of `model`, neutral, with the head at the entity's origin.
    pub fn new(model: Handle<AvatarModel>) -> Self {
        Avatar {
            model,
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

/// The expression code the decoders get for this avatar, or why there is
/// none (the message is logged once when it appears).
#[derive(Component, Clone, Debug, PartialEq)]
pub struct ExpressionInput(pub Result<Vec<f32>, String>);

/// The code of `drive` for `model`, or what is wrong (naming the package).
pub fn resolve(drive: &AvatarDrive, model: &AvatarModel) -> Result<Vec<f32>, String> {
    let z_dim = model.manifest.config.z_dim;
    let bank = &model.manifest.expression_bank;
    match drive {
        AvatarDrive::Neutral => Ok(vec![0.0; z_dim]),
        AvatarDrive::ExpressionCode(z) if z.len() == z_dim && z.iter().all(|v| v.is_finite()) => {
            Ok(z.clone())
        }
        AvatarDrive::ExpressionCode(z) if z.len() != z_dim => Err(format!(
            "the expression code has {} values, the package's z_dim is {z_dim}",
            z.len()
        )),
        AvatarDrive::ExpressionCode(_) => Err("the expression code is not finite".into()),
        AvatarDrive::Bank(BankEntry::Index(i)) => {
            bank.get(*i).map(|c| c.z.clone()).ok_or_else(|| {
                format!(
                    "expression bank entry {i} does not exist (the package has {})",
                    bank.len()
                )
            })
        }
        AvatarDrive::Bank(BankEntry::Name(n)) => bank
            .iter()
            .find(|c| &c.name == n)
            .map(|c| c.z.clone())
            .ok_or_else(|| {
                let names: Vec<&str> = bank.iter().take(5).map(|c| c.name.as_str()).collect();
                format!(
                    "no expression bank entry named {n:?} (the package has {}: {}{})",
                    bank.len(),
                    names.join(", "),
                    if bank.len() > 5 { ", ..." } else { "" }
                )
            }),
        AvatarDrive::Blendshapes(w) => match &model.expression {
            None => Err(
                "blendshape drive: the package has no expression model (expression.onnx; \
                 `travatar-train expression` adds one to a run before export): drive it with \
                 an expression code or a bank entry instead"
                    .into(),
            ),
            Some(Err(why)) => Err(format!("blendshape drive: {why}")),
            Some(Ok(_)) if w.iter().any(|v| !v.is_finite()) => {
                Err("blendshape drive: the weights are not finite".into())
            }
            Some(Ok(e)) => e.run(w).map_err(|m| format!("blendshape drive: {m}")),
        },
    }
}

/// Sets every avatar's [`ExpressionInput`] when its drive or model changes
/// (or its model finishes loading).
pub fn resolve_drive(
    mut commands: Commands,
    models: Res<Assets<AvatarModel>>,
    mut events: MessageReader<AssetEvent<AvatarModel>>,
    avatars: Query<(Entity, &Avatar, Option<&ExpressionInput>, Ref<Avatar>)>,
) {
    let changed_models: Vec<AssetId<AvatarModel>> = events
        .read()
        .filter_map(|e| match e {
            AssetEvent::LoadedWithDependencies { id } | AssetEvent::Modified { id } => Some(*id),
            _ => None,
        })
        .collect();
    for (entity, avatar, current, tracked) in &avatars {
        let model_changed = changed_models.contains(&avatar.model.id());
        if current.is_some() && !tracked.is_changed() && !model_changed {
            continue;
        }
        let Some(model) = models.get(&avatar.model) else {
            continue;
        };
        let code = resolve(&avatar.drive, model);
        if current.map(|c| &c.0) != Some(&code) {
            // Logged when it appears, not again while it stays the same.
            if let Err(e) = &code {
                error!("avatar {entity}: {e}");
            }
            commands.entity(entity).insert(ExpressionInput(code));
        }
    }
}

/// The system set of [`resolve_drive`] (in `PreUpdate`): drive sources
/// that write [`Avatar::drive`] run before it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ResolveDriveSystems;

/// Turns drives into expression codes ([`resolve_drive`], in `PreUpdate`).
pub struct AvatarDrivePlugin;

impl Plugin for AvatarDrivePlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(PreUpdate, resolve_drive.in_set(ResolveDriveSystems));
    }
}
