//! `travatar-capture render-scene`: renders a scene file (docs/scene.md) from
//! one rig camera with the CPU reference marcher and writes a PNG.

use anyhow::{Context, bail};
use std::path::PathBuf;
use std::time::Instant;
use travatar_core::raymarch::Background;
use travatar_core::rig::Rig;
use travatar_core::scene::{Scene, write_png};

/// Arguments of `travatar-capture render-scene`.
#[derive(clap::Args, Debug)]
pub struct RenderSceneArgs {
    /// The scene file: primitives, voxels and head pose of one frame.
    pub scene: PathBuf,
    /// rig.json holding the camera.
    #[arg(long)]
    pub rig: PathBuf,
    /// Name of the rig camera to render from (its size is the image size).
    #[arg(long)]
    pub camera: String,
    /// Output PNG: 16-bit linear RGB (values clamped to [0, 1]), the image
    /// composited over the background as `rgb + (1 - alpha) * background`.
    #[arg(long)]
    pub out: PathBuf,
    /// Write an 8-bit sRGB preview instead of 16-bit linear.
    #[arg(long)]
    pub srgb: bool,
    /// Linear background colour `R,G,B` (one argument, e.g. `0,0.5,1`:
    /// three finite non-negative numbers), replacing the scene's (black when
    /// the scene has none).
    #[arg(long, value_parser = parse_rgb, value_name = "R,G,B")]
    pub background: Option<[f32; 3]>,
    /// Also write the accumulated alpha to this PNG (16-bit grey in RGB).
    #[arg(long, value_name = "PNG")]
    pub alpha_out: Option<PathBuf>,
}

/// Parses `R,G,B`: three comma-separated finite non-negative numbers.
fn parse_rgb(text: &str) -> Result<[f32; 3], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [r, g, b] = parts.as_slice() else {
        return Err(format!(
            "expected R,G,B (three comma-separated numbers, e.g. 0,0.5,1), got {text:?} ({} values)",
            parts.len()
        ));
    };
    let mut out = [0.0f32; 3];
    for (o, (name, v)) in out.iter_mut().zip([("R", r), ("G", g), ("B", b)]) {
        let x: f32 = v
            .parse()
            .map_err(|_| format!("{name} of {text:?}: {v:?} is not a number"))?;
        if !(x.is_finite() && x >= 0.0) {
            return Err(format!(
                "{name} of {text:?}: {x} must be finite and non-negative"
            ));
        }
        *o = x;
    }
    Ok(out)
}

/// Runs `travatar-capture render-scene`; prints the render's counters as JSON.
pub fn run(args: RenderSceneArgs) -> anyhow::Result<()> {
    let rig = Rig::load(&args.rig)?;
    let Some(camera) = rig.camera(&args.camera) else {
        let names: Vec<&str> = rig.cameras.iter().map(|c| c.name.as_str()).collect();
        bail!(
            "{}: no camera named {:?} (cameras: {})",
            args.rig.display(),
            args.camera,
            names.join(", ")
        );
    };
    let mut scene = Scene::load(&args.scene)?;
    if let Some(bg) = args.background {
        scene.background = Some(bg);
    }
    let start = Instant::now();
    let img = scene
        .render(camera)
        .with_context(|| format!("rendering {}", args.scene.display()))?;
    let seconds = start.elapsed().as_secs_f64();
    write_png(&args.out, img.width, img.height, &img.image, args.srgb)?;
    if let Some(path) = &args.alpha_out {
        let grey: Vec<f32> = img.alpha.iter().flat_map(|&a| [a, a, a]).collect();
        write_png(path, img.width, img.height, &grey, args.srgb)?;
    }
    let s = img.stats;
    let mean_alpha = img.alpha.iter().map(|&a| a as f64).sum::<f64>() / img.alpha.len() as f64;
    let report = serde_json::json!({
        "scene": args.scene,
        "camera": camera.name,
        "width": img.width,
        "height": img.height,
        "n_prim": scene.primitives.len(),
        "m": scene.m,
        "background": match scene.background() { Background::Color(c) => c, _ => [0.0; 3] },
        "mean_alpha": mean_alpha,
        "rays": s.rays,
        "rays_hit": s.rays_hit,
        "rays_saturated": s.rays_saturated,
        "boxes_gathered": s.hits,
        "max_boxes_per_ray": s.max_hits,
        "steps": s.steps,
        "samples": s.samples,
        "seconds": seconds,
        "rays_per_second": s.rays as f64 / seconds,
        "samples_per_second": s.samples as f64 / seconds,
        "out": args.out,
        "encoding": if args.srgb { "srgb8" } else { "linear16" },
    });
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use travatar_core::rig::{Light, RIG_VERSION};
    use travatar_core::scene::{demo_camera, demo_head};

    #[test]
    fn renders_the_demo_scene_from_a_rig_camera() {
        let dir =
            std::env::temp_dir().join(format!("travatar-render-scene-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let rig = Rig {
            version: RIG_VERSION,
            units: "mm".into(),
            lights: vec![Light {
                id: 0,
                position: [0.0, 1000.0, 0.0],
            }],
            cameras: vec![demo_camera(40, 32)],
        };
        rig.save(&dir.join("rig.json")).unwrap();
        demo_head(16, 4, 1)
            .unwrap()
            .save(&dir.join("head.scene"))
            .unwrap();
        let args = |camera: &str| RenderSceneArgs {
            scene: dir.join("head.scene"),
            rig: dir.join("rig.json"),
            camera: camera.into(),
            out: dir.join("head.png"),
            srgb: false,
            background: Some([0.0, 0.5, 1.0]),
            alpha_out: Some(dir.join("alpha.png")),
        };
        run(args("demo")).unwrap();
        // PNG IHDR: width, height (big-endian u32), bit depth, colour type 2 (RGB).
        let png = std::fs::read(dir.join("head.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let be = |at: usize| u32::from_be_bytes(png[at..at + 4].try_into().unwrap());
        assert_eq!((be(16), be(20), png[24], png[25]), (40, 32, 16, 2));
        assert!(dir.join("alpha.png").exists());
        let e = run(args("nope")).unwrap_err().to_string();
        assert!(e.contains("no camera named \"nope\""), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn background_parses_the_documented_form() {
        assert_eq!(parse_rgb("0,0.5,1"), Ok([0.0, 0.5, 1.0]));
        assert_eq!(parse_rgb(" 2 , 3,4 "), Ok([2.0, 3.0, 4.0]));
        for bad in [
            "0,0.5",
            "0,0.5,1,2",
            "0,x,1",
            "0,-1,1",
            "0,inf,1",
            "0,NaN,1",
            "",
        ] {
            assert!(parse_rgb(bad).is_err(), "{bad:?}");
        }
    }
}
