//! The lighting of the default light stage from the shipped HDR maps.
//!
//! For every map in `assets/env/`, converts it to the 356-light vector of
//! `assets/rigs/lightstage-356.json` and writes `<out>/<map>.png`: the map with
//! its light cells and light positions (top), and what the stage plays for it,
//! each cell filled with its light's colour (bottom). Also writes
//! `<out>/lighting.png`, all maps side by side, and prints a summary table.
//!
//! `cargo run --example lighting -- [--out DIR]` (default `target/demo`).

use std::path::{Path, PathBuf};
use travatar::core::envmap::{CellMode, CellTable, EnvMap, cells_png};
use travatar::core::rig::Rig;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = match args.iter().position(|a| a == "--out") {
        Some(k) => PathBuf::from(args.get(k + 1).ok_or("--out needs a folder")?),
        None => PathBuf::from("target/demo"),
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let rig = Rig::load(&root.join("assets/rigs/lightstage-356.json"))?;
    let mut maps: Vec<PathBuf> = std::fs::read_dir(root.join("assets/env"))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| matches!(p.extension().and_then(|e| e.to_str()), Some("exr" | "hdr")))
        .collect();
    maps.sort();
    if maps.is_empty() {
        return Err("no .exr or .hdr maps in assets/env".into());
    }
    std::fs::create_dir_all(&out)?;
    println!(
        "{:<10} {:>9} {:>28} {:>12} {:>9}",
        "map", "size", "mean radiance (r, g, b)", "max light", "clamped"
    );
    let mut sheets = Vec::new();
    for path in &maps {
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        let (map, report) = EnvMap::load(path)?;
        let table = CellTable::build(
            &rig.light_directions(),
            map.width,
            map.height,
            CellMode::Sphere,
            0.0,
        )?;
        let light = table.convert(&map, 0.0)?;
        let gain = cells_png::preview_gain(&map);
        let mut picture = cells_png::draw(&map, &table)?;
        picture.extend(cells_png::draw_lights(&table, &light, gain)?);
        let (w, h) = (map.width, 2 * map.height);
        let file = out.join(format!("{name}.png"));
        cells_png::write_srgb_png(&picture, w, h, &file)?;
        let m = map.mean_radiance();
        let max = light
            .r
            .iter()
            .chain(&light.g)
            .chain(&light.b)
            .fold(0.0f32, |a, b| a.max(*b));
        println!(
            "{name:<10} {:>9} {:>28} {max:>12.3} {:>9}",
            format!("{}x{}", map.width, map.height),
            format!("{:.3}, {:.3}, {:.3}", m[0], m[1], m[2]),
            report.clamped_negative
        );
        sheets.push((picture, w, h));
    }
    let (h, total_w) = (sheets[0].2, sheets.iter().map(|s| s.1).sum::<usize>());
    if sheets.iter().all(|s| s.2 == h) {
        let mut sheet = vec![0u8; 3 * total_w * h];
        let mut x0 = 0;
        for (pic, w, _) in &sheets {
            for j in 0..h {
                sheet[3 * (j * total_w + x0)..3 * (j * total_w + x0 + w)]
                    .copy_from_slice(&pic[3 * j * w..3 * (j + 1) * w]);
            }
            x0 += w;
        }
        cells_png::write_srgb_png(&sheet, total_w, h, &out.join("lighting.png"))?;
    }
    println!("pictures in {}", out.display());
    Ok(())
}
