//! The seam between whatever produces an avatar's frames (a package's
//! decoders, a scene file, a test) and the render plugin: one decoded frame in
//! model space on an entity whose `Transform` places the head.

use crate::coords::head_pose_transform;
use bevy::prelude::*;
use std::sync::Arc;
use travatar_core::primitives::Primitive;
use travatar_core::raymarch::{self, HeadPose, MarchOptions, Volume};
use travatar_core::scene::Scene;

/// One decoded frame in normalised model space (millimetres / `volradius`):
/// the posed primitives and their voxels `[n_prim][z][y][x][rgba]` (linear
/// RGB radiance, alpha a density per model unit), as the reference marcher
/// takes them. Immutable once built: a new frame is a new `AvatarFrame`.
#[derive(Clone, Debug, PartialEq)]
pub struct AvatarFrame {
    primitives: Vec<Primitive>,
    voxels: Vec<f32>,
    m: usize,
    volradius: f32,
}

impl AvatarFrame {
    /// A frame; refuses what the reference marcher would refuse (voxel count,
    /// non-finite or negative values, degenerate primitives), naming it.
    pub fn new(
        primitives: Vec<Primitive>,
        voxels: Vec<f32>,
        m: usize,
        volradius: f32,
    ) -> travatar_core::Result<Self> {
        let opts = MarchOptions {
            volradius,
            ..MarchOptions::default()
        };
        let vol = Volume {
            primitives: &primitives,
            voxels: &voxels,
            m,
        };
        raymarch::validate(&HeadPose::IDENTITY, &vol, &opts)?;
        Ok(AvatarFrame {
            primitives,
            voxels,
            m,
            volradius,
        })
    }

    /// The posed primitives, model space.
    pub fn primitives(&self) -> &[Primitive] {
        &self.primitives
    }

    /// `n_prim * m^3 * 4` floats, `[n_prim][z][y][x][rgba]`.
    pub fn voxels(&self) -> &[f32] {
        &self.voxels
    }

    /// Voxels per side.
    pub fn m(&self) -> usize {
        self.m
    }

    /// Millimetres per model unit.
    pub fn volradius(&self) -> f32 {
        self.volradius
    }

    /// As the reference marcher takes it.
    pub fn volume(&self) -> Volume<'_> {
        Volume {
            primitives: &self.primitives,
            voxels: &self.voxels,
            m: self.m,
        }
    }
}

/// The frame an avatar entity shows. The entity's `Transform` is the head
/// pose in metres ([`crate::coords::head_pose_transform`]); the render
/// plugin extracts the frame to the render world whenever this component
/// changes (replace the `Arc` to show a new frame) and ray-marches it in
/// every 3D camera. Hidden entities (`Visibility`) are not drawn.
#[derive(Component, Clone, Debug)]
#[require(Transform, Visibility)]
pub struct AvatarPrimitives(pub Arc<AvatarFrame>);

impl AvatarPrimitives {
    /// Wraps a frame.
    pub fn new(frame: AvatarFrame) -> Self {
        AvatarPrimitives(Arc::new(frame))
    }

    /// The component and the transform (head pose) of a scene file's frame.
    pub fn from_scene(scene: &Scene) -> travatar_core::Result<(Self, Transform)> {
        let frame = AvatarFrame::new(
            scene.primitives.clone(),
            scene.voxels.clone(),
            scene.m,
            scene.volradius,
        )?;
        Ok((
            AvatarPrimitives::new(frame),
            head_pose_transform(&scene.head_pose),
        ))
    }
}
