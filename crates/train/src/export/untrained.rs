//! A package of an untrained model: a preset's sizes, the model's random
//! initialisation (seeded), a procedural head template and the rig's
//! lights. Not an avatar anyone would look at: it has the size, graph and
//! weight statistics of a real one, so decoders and players can be
//! benchmarked at the paper's size without two days of training
//! (`travatar-train untrained --preset paper`, docs/performance.md).

use std::path::Path;

use burn::prelude::*;
use travatar_core::Result;
use travatar_core::config::AvatarConfig;
use travatar_core::mesh::procedural;
use travatar_core::package::{LightScale, Lights, Package, Provenance};
use travatar_core::primitives::PrimitiveLayout;
use travatar_core::rig::Rig;

use super::{ExportSpec, export_package};
use crate::model::AvatarModelConfig;

/// Rings and segments of the procedural head closest to `n_mesh` vertices
/// (`(rings + 1) (segments + 1)`, about twice as many segments as rings).
fn head_resolution(n_mesh: usize) -> (usize, usize) {
    let rings = ((n_mesh as f64 / 2.0).sqrt().round() as usize).max(2);
    let segments = (n_mesh / (rings + 1)).saturating_sub(1).max(3);
    (rings, segments)
}

/// Exports an untrained model of `config`'s sizes (its `n_mesh` and
/// `n_lights` taken from the template and `rig`) to `out`, atomically.
pub fn export_untrained(
    config: &AvatarConfig,
    rig: &Rig,
    seed: u64,
    out: &Path,
) -> Result<Package> {
    let (rings, segments) = head_resolution(config.n_mesh);
    let template = procedural::head(rings, segments);
    let mut config = config.clone();
    config.n_mesh = template.n_vertices();
    config.n_lights = rig.lights.len();
    config.validate()?;
    let device = Device::flex();
    device.seed(seed);
    let model = AvatarModelConfig::from_avatar(&config, 1)?.init(&device);
    let positions: Vec<f32> = template
        .positions
        .iter()
        .flat_map(|p| (*p / config.volradius_mm).to_array())
        .collect();
    let model = model.with_template(Tensor::<2>::from_data(
        TensorData::new(positions, [template.n_vertices(), 3]),
        &device,
    ));
    let layout = PrimitiveLayout::new(&template, config.prim_grid())?;
    let ones = vec![1.0f32; config.n_lights];
    let spec = ExportSpec {
        config: &config,
        layout: &layout,
        template: &template,
        lights: Lights::from_rig(rig),
        light_scale: LightScale::from_light_vectors([ones.as_slice()]).expect("one light vector"),
        provenance: Provenance {
            dataset: "none: an untrained model (random initialisation)".into(),
            notes: format!("travatar-train untrained, seed {seed}"),
            ..Default::default()
        },
        expression_bank: Vec::new(),
        expression: None,
    };
    export_package(&model, &spec, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn head_resolution_is_near_the_vertex_count() {
        for n in [50usize, 2000, 7306] {
            let (r, s) = head_resolution(n);
            let got = (r + 1) * (s + 1);
            assert!(got.abs_diff(n) * 10 <= n, "{n}: {got}");
        }
    }
}
