//! `travatar-capture lights`: the light vector of an environment map for a
//! rig, printed as `{"r": [...], "g": [...], "b": [...]}` (rig order).
//!
//! Limits: rigs of at most [`envmap::MAX_LIGHTS`] lights, maps of at most
//! [`envmap::MAX_MAP_WIDTH`] x [`envmap::MAX_MAP_HEIGHT`] pixels. Every
//! printed intensity is finite: a map or exposure whose light vector
//! overflows 32-bit floats fails, naming the light and channel.

use anyhow::Context;
use std::path::PathBuf;
use travatar_core::envmap::{self, CellMode, CellTable, EnvMap, cells_png};
use travatar_core::rig::Rig;

/// How light cells are drawn on the sphere.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Mode {
    /// Spherical Voronoi cells (nearest light by angle).
    Sphere,
    /// The paper's literal variant: a planar Voronoi diagram in the lat-long image.
    Equirect,
}

/// Arguments of `travatar-capture lights`.
#[derive(clap::Args)]
pub struct LightsArgs {
    /// Lat-long environment map (.exr or Radiance .hdr).
    #[arg(long, value_name = "MAP")]
    env: PathBuf,
    /// The stage's rig.json (light positions; rig order = output order).
    #[arg(long, value_name = "RIG.json")]
    rig: PathBuf,
    /// Turn the map about +y by this many degrees.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    rotate: f64,
    /// Scale the radiance by 2^EV.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    exposure: f64,
    /// How the cells are drawn.
    #[arg(long, value_enum, default_value = "sphere")]
    mode: Mode,
    /// Also draw the cells and light positions over the map into this PNG.
    #[arg(long, value_name = "FILE")]
    cells_png: Option<PathBuf>,
}

/// Runs `travatar-capture lights`.
pub fn run(args: LightsArgs) -> anyhow::Result<()> {
    let rig = Rig::load(&args.rig)?;
    if rig.n_lights() > envmap::MAX_LIGHTS {
        anyhow::bail!(
            "rig {}: {} lights, more than the {} that `lights` supports",
            args.rig.display(),
            rig.n_lights(),
            envmap::MAX_LIGHTS
        );
    }
    let (map, report) = EnvMap::load(&args.env)?;
    if let Some(w) = report.negative_warning(&args.env.display().to_string()) {
        eprintln!("warning: {w}");
    }
    let mode = match args.mode {
        Mode::Sphere => CellMode::Sphere,
        Mode::Equirect => CellMode::Equirect,
    };
    let table = CellTable::build(
        &rig.light_directions(),
        map.width,
        map.height,
        mode,
        args.rotate,
    )?;
    if !table.empty_cells().is_empty() {
        let ids: Vec<String> = table
            .empty_cells()
            .iter()
            .map(|e| rig.lights[e.light].id.to_string())
            .collect();
        eprintln!(
            "warning: {}: the {}x{} map is too small for the rig: {} lights get no pixel (ids {}); \
             each takes the radiance of the pixel its direction falls in",
            args.env.display(),
            map.width,
            map.height,
            ids.len(),
            ids.join(", ")
        );
    }
    let light = table
        .convert(&map, args.exposure)
        .with_context(|| format!("{} at {} EV", args.env.display(), args.exposure))?;
    for (c, values) in [("r", &light.r), ("g", &light.g), ("b", &light.b)] {
        if let Some(k) = values.iter().position(|v| !v.is_finite()) {
            anyhow::bail!(
                "{}: light {k}, channel {c} is {} (not finite); nothing printed",
                args.env.display(),
                values[k]
            );
        }
    }
    if let Some(path) = &args.cells_png {
        cells_png::write_png(&map, &table, path)?;
    }
    println!(
        "{}",
        serde_json::to_string(&light).context("serialising the light vector")?
    );
    Ok(())
}
