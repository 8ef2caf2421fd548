//! The second stage of the NL + TS baseline (paper section 5.4, after Bi
//! et al. 2021): an NL avatar trained on data that a first-stage OLAT
//! model synthesises under environment lighting.
//!
//! The first stage is a finished run of the `ours` variant: its appearance
//! is linear in the light vector with no bias, so its render under
//! `l = sum_i l_i e_i` *is* the sum of its 356 OLAT predictions weighted by
//! the environment, computed in one decode instead of 356. Each step of the
//! second stage draws, per batch image, a grey environment from an
//! [`EnvLightBank`] (the same kind of light as the NL + ENV data), scaled to
//! the frame's total light; the teacher renders the batch's rays of that
//! frame and camera under it, composited over the same plates with its own
//! camera calibration, and those values replace the captured pixels as the
//! student's targets. The student sees the captured encoder views, as at
//! test time.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::prelude::*;
use travatar_core::dataset::Dataset;
use travatar_core::envmap::EnvLightBank;
use travatar_core::primitives::PrimitiveLayout;

use super::Variant;
use crate::checkpoint::Checkpoint;
use crate::data;
use crate::model::{AvatarInputs, AvatarModel, LightInput, ViewFrame};
use crate::render::{LayoutTensors, RayBatch, RenderOptions, render_batch};
use crate::run::{RunInfo, TwoStage, files, load_checkpoint};

/// The folder of the shipped training environments (`assets/env/train`
/// of the workspace this binary was built in; none of the test maps).
pub fn default_env_dir() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/env/train"
    ))
}

/// The loaded first stage; see the module docs.
pub struct Teacher {
    model: AvatarModel,
    layout: LayoutTensors,
    bank: EnvLightBank,
    view_frame: ViewFrame,
}

impl Teacher {
    /// Opens the teacher of `stage` for the student run `student` on `ds`:
    /// refuses a teacher that is not an `ours` run of the same dataset
    /// (fingerprint, template placement, encoder cameras, marching volume)
    /// or whose checkpoint moved on since the student started.
    pub fn open(
        stage: &TwoStage,
        student: &RunInfo,
        ds: &Dataset,
        device: &Device,
    ) -> Result<Teacher> {
        let dir = &stage.teacher;
        let what = format!("the nl-ts teacher run {}", dir.display());
        let info = RunInfo::load(dir).with_context(|| what.clone())?;
        if info.variant != Variant::Ours.name() {
            bail!(
                "{what} is variant {}; the first stage must be a run of --variant ours (its appearance is linear in the light, so its render under an environment is the sum of its OLAT predictions)",
                info.variant
            );
        }
        data::check_matches(&info.config, &info.fingerprint.cameras, ds, &what)?;
        let same = info.fingerprint == student.fingerprint
            && info.template.origin == student.template.origin
            && info.encoder_input() == student.encoder_input()
            && info.config.volradius_mm == student.config.volradius_mm;
        if !same {
            bail!(
                "{what} was not fitted on this dataset the way this run is (dataset fingerprint, template placement, encoder cameras, views or crop, or volradius differ): train the teacher on {} first",
                ds.dir().display()
            );
        }
        let path = dir.join(files::CHECKPOINT);
        let ckpt = Checkpoint::load(&path)?;
        if ckpt.meta.iteration != stage.teacher_iteration {
            bail!(
                "{}: the teacher is at iteration {}, but this run's second stage started from its iteration {}; an exact resume needs the same teacher",
                path.display(),
                ckpt.meta.iteration,
                stage.teacher_iteration
            );
        }
        let (model, _) = load_checkpoint(&ckpt, &info, device, &path)?;
        let template = travatar_core::mesh::load_gltf(&dir.join(files::TEMPLATE))?;
        let layout = PrimitiveLayout::new(&template, info.config.prim_grid())?;
        let bank = EnvLightBank::load_dir(&stage.env_dir, &ds.rig().light_directions(), stage.yaws)
            .with_context(|| {
                format!(
                    "the nl-ts training environments in {}",
                    stage.env_dir.display()
                )
            })?;
        Ok(Teacher {
            model: model.no_grad(),
            layout: LayoutTensors::new(&layout, device),
            bank,
            view_frame: info.view_frame,
        })
    }

    /// The environment bank the targets are synthesised under.
    pub fn bank(&self) -> &EnvLightBank {
        &self.bank
    }

    /// The teacher's recorded values of `rays` (linear radiance, `[B][R][3]`
    /// flattened like [`RayBatch::target`]) for the encoder `views` (one
    /// row per frame, each frame seen by `views_per_frame` consecutive
    /// images), the environment `light` `[B, n_lights]` and view directions
    /// `dirs` `[B, 3]`.
    pub fn targets(
        &self,
        views: Tensor<4>,
        views_per_frame: usize,
        light: Tensor<2>,
        dirs: Tensor<2>,
        rays: &RayBatch,
        render: &RenderOptions,
    ) -> Vec<f32> {
        let out = self.model.forward_views(
            AvatarInputs {
                view_frame: self.view_frame,
                views,
                light: LightInput::Grey(light),
                view_dir: dirs,
                eps: None,
            },
            views_per_frame,
        );
        let rendered = render_batch(&self.model, &out, &self.layout, rays, render);
        let color: Vec<f32> = rendered
            .color
            .detach()
            .into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .expect("f32 tensor data");
        // Recorded values are radiance x gain (clamped): back to radiance.
        let per_image = rays.rays_per_image * 3;
        color
            .chunks_exact(per_image)
            .zip(&rays.gain)
            .flat_map(|(c, &g)| c.iter().map(move |v| v / g.max(1e-12)))
            .collect()
    }
}
