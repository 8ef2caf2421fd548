//! Times `render_batch` (composition, the ray-march op, image formation)
//! with the model's forward and the whole backward on the flex backend (CPU):
//! `cargo run --release -p travatar-train --example render_timing
//! [-- PRESET [RAYS [ITERS]]]` (defaults: small 4096 5).
//!
//! The template is the procedural head, seen by one camera from 700 mm with
//! the head filling the image; batch 1, a grey plate. Images with fewer
//! pixels than rays (the tiny preset's) are enlarged to a square that holds
//! them.

use std::time::Instant;

use burn::prelude::*;
use burn::tensor::Distribution;
use glam::DVec3;
use travatar_core::config::AvatarConfig;
use travatar_core::imageio::LinearImage;
use travatar_core::mesh::procedural;
use travatar_core::primitives::{PrimitiveLayout, to_model_units};
use travatar_core::raymarch::look_at;
use travatar_train::model::*;
use travatar_train::render::*;

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let preset = args.first().map(String::as_str).unwrap_or("small");
    let rays: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(4096);
    let iters: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(5);
    let mut cfg = AvatarConfig::preset(preset).unwrap_or_else(|e| {
        eprintln!("error: {e}");
        std::process::exit(2)
    });
    if cfg.image_width * cfg.image_height < rays {
        // The tiny preset's 32 x 24 images have fewer pixels than rays.
        let side = (rays as f64).sqrt().ceil() as usize;
        (cfg.image_width, cfg.image_height) = (side, side);
    }
    let mesh = procedural::head(32, 48);
    cfg.n_mesh = mesh.positions.len();
    let device = Device::flex().autodiff();
    device.seed(0);
    let layout = PrimitiveLayout::new(&mesh, cfg.prim_grid()).unwrap();
    let lt = LayoutTensors::new(&layout, &device);
    let template: Vec<f32> = to_model_units(&mesh.positions, cfg.volradius_mm)
        .iter()
        .flat_map(|p| p.to_array())
        .collect();
    let model = AvatarModelConfig::from_avatar(&cfg, 2)
        .unwrap()
        .init(&device)
        .with_template(Tensor::from_data(
            TensorData::new(template, [cfg.n_mesh, 3]),
            &device,
        ));
    let (w, h) = (cfg.image_width as u32, cfg.image_height as u32);
    let focal = 0.9 * h as f64 * 700.0 / 260.0;
    let cam = look_at(
        "c",
        w,
        h,
        focal,
        DVec3::new(0.0, 0.0, 700.0),
        DVec3::ZERO,
        DVec3::Y,
    );
    let image = LinearImage::filled(w, h, 3, 0.4).unwrap();
    let plate = LinearImage::filled(w, h, 3, 0.6).unwrap();
    let inputs = AvatarInputs {
        view_frame: ViewFrame::World,
        views: Tensor::random(
            [1, 3, cfg.encoder_res, cfg.encoder_res],
            Distribution::Normal(0.0, 1.0),
            &device,
        ),
        light: LightInput::Grey(Tensor::random(
            [1, cfg.n_lights],
            Distribution::Uniform(0.0, 1.0),
            &device,
        )),
        view_dir: Tensor::from_data(TensorData::new(vec![0.0f32, 0.0, 1.0], [1, 3]), &device),
        eps: None,
    };
    let opts = RenderOptions::from_avatar(&cfg);
    println!(
        "preset {preset}: n_prim {}, m {}, {rays} rays on {w}x{h}, {} threads",
        cfg.n_prim,
        cfg.m,
        rayon_threads()
    );
    println!("iter  sample ms  model fwd ms  render fwd ms  backward ms  alpha>0");
    for it in 0..iters {
        let t = Instant::now();
        let sample = ImageSample {
            camera: &cam,
            camera_index: 1,
            image: &image,
            background: Some(&plate),
            gain: 1.0,
            focus: None,
        };
        let batch = sample_rays(
            &[sample],
            &SampleOptions {
                rays_per_image: rays,
                seed: it as u64,
                jitter: true,
                focus_fraction: 0.0,
            },
        )
        .unwrap();
        let t_sample = ms(t);
        let t = Instant::now();
        let out = model.forward(inputs.clone());
        let _ = out.vertices.clone().into_data();
        let t_model = ms(t);
        let t = Instant::now();
        let r = render_batch(&model, &out, &lt, &batch, &opts);
        let loss = r.l1();
        let hit = r
            .alpha
            .clone()
            .greater_elem(0.0)
            .int()
            .sum()
            .into_scalar::<i64>();
        let t_render = ms(t);
        let t = Instant::now();
        let grads = loss.backward();
        let _ = model.opacity.net.fc.weight.val().grad(&grads);
        let t_back = ms(t);
        println!(
            "{it:>4}  {t_sample:>9.1}  {t_model:>12.1}  {t_render:>13.1}  {t_back:>11.1}  {hit:>7}"
        );
    }
}

fn rayon_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
