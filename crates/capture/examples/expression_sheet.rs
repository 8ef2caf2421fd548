//! A contact sheet of every predefined expression of the synthetic subject
//! (`synth::performance::EXPRESSIONS`), seen by two cameras of the small
//! preset's stage (`400001` and `400111`) under uniform white light.
//!
//! `cargo run -p travatar-capture --example expression_sheet [OUT.png]`
//! writes the PNG to `OUT.png`, by default `target/expression_sheet.png` of
//! the workspace.

use std::path::PathBuf;
use travatar_capture::synth::blendshapes;
use travatar_capture::synth::performance::{EXPRESSIONS, Pose};
use travatar_capture::synth::preset::default_env_dir;
use travatar_capture::synth::preview::contact_sheet;
use travatar_capture::synth::stage::white;
use travatar_capture::synth::{Preset, Stage, SynthConfig};

fn main() -> anyhow::Result<()> {
    let out = match std::env::args_os().nth(1) {
        Some(path) => PathBuf::from(path),
        None => PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../target/expression_sheet.png"
        )),
    };
    let mut config = SynthConfig::new(Preset::Small, 0, &default_env_dir());
    config.cameras = vec!["400001".into(), "400111".into()];
    config.long_side = 256;
    let stage = Stage::new(&config)?;
    let light = white(&vec![0.08; stage.emitters.len()]);
    let mut images = Vec::new();
    for (name, pairs) in EXPRESSIONS {
        let mut weights = vec![0.0; stage.template.morph_targets.len()];
        for (shape, value) in pairs.iter() {
            let i = blendshapes::index(shape)
                .ok_or_else(|| anyhow::anyhow!("expression {name}: unknown blendshape {shape}"))?;
            weights[i] = *value;
        }
        let posed = stage.pose(&weights, &Pose::IDENTITY);
        let shot = stage.shoot(&posed, &light);
        images.extend(shot.images.into_iter().take(2));
    }
    // Gain 0.5 on every tile; ten tiles a row.
    let tiles: Vec<_> = images.iter().map(|i| (i, 0.5f32)).collect();
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    contact_sheet(&tiles, 10, &out)?;
    println!("{}", out.display());
    Ok(())
}
