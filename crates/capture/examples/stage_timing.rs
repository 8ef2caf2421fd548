//! How long each part of the synthetic light stage takes, per preset:
//! setting the stage up, light transport, shading, shading with
//! rasterisation, and a full shot of every camera with background plates.
//!
//! Prints a Markdown table (wall-clock seconds):
//! `cargo run -p travatar-capture --example stage_timing` (the dev profile
//! already optimises this crate and its numeric dependencies).

use std::time::Instant;
use travatar_capture::synth::head::vertex_normals;
use travatar_capture::synth::performance::Pose;
use travatar_capture::synth::preset::default_env_dir;
use travatar_capture::synth::stage::white;
use travatar_capture::synth::transport::Transport;
use travatar_capture::synth::{Posed, Preset, Stage, SynthConfig};

fn main() -> anyhow::Result<()> {
    println!("rayon threads: {}\n", rayon::current_num_threads());
    println!(
        "| preset | setup (s) | transport (s) | transport entries | shade (s) | shade+raster (s) | shoot (s) |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for preset in [Preset::Tiny, Preset::Small] {
        let config = SynthConfig::new(preset, 0, &default_env_dir());
        let t = Instant::now();
        let stage = Stage::new(&config)?;
        let setup = t.elapsed().as_secs_f64();

        let weights = vec![0.0; stage.template.morph_targets.len()];
        let t = Instant::now();
        let positions = stage.positions(&weights, &Pose::IDENTITY);
        let normals = vertex_normals(&positions, &stage.template.triangles, &stage.weld);
        let transport = Transport::compute(
            &positions,
            &normals,
            &stage.template.triangles,
            &stage.emitters,
            stage.shadow_res,
        );
        let transport_s = t.elapsed().as_secs_f64();
        let entries = transport.len();
        let posed = Posed {
            positions,
            normals,
            transport,
            closure: stage.closure(&weights),
        };

        let light = white(&vec![0.05; stage.emitters.len()]);
        let eyes: Vec<_> = stage.views.iter().map(|v| v.centre).collect();
        let t = Instant::now();
        let _ = posed.transport.shade(
            &posed.positions,
            &posed.normals,
            &stage.shininess,
            &eyes,
            &light,
        );
        let shade = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let _ = stage.foregrounds(&posed, &light);
        let raster = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let _ = stage.shoot(&posed, &light);
        let shoot = t.elapsed().as_secs_f64();
        println!(
            "| {preset:?} | {setup:.3} | {transport_s:.3} | {entries} | {shade:.3} | {raster:.3} | {shoot:.3} |"
        );
    }
    Ok(())
}
