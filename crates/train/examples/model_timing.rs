//! Times the model's forward and backward passes on the flex backend (CPU)
//! and prints a table: `cargo run --release -p travatar-train --example
//! model_timing [-- PRESET [BATCH [ITERS]]]` (defaults: small 1 5).
//!
//! Decoders only: the ray marcher and the image losses are not included.

use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::Distribution;
use travatar_core::config::AvatarConfig;
use travatar_train::model::encoder::kl_divergence;
use travatar_train::model::*;

fn randn<const D: usize>(shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), device)
}

fn inputs(cfg: &AvatarConfig, b: usize, device: &Device) -> AvatarInputs {
    AvatarInputs {
        view_frame: ViewFrame::World,
        views: randn([b, 3, cfg.encoder_res, cfg.encoder_res], device),
        light: LightInput::Grey(Tensor::random(
            [b, cfg.n_lights],
            Distribution::Uniform(0.0, 1.0),
            device,
        )),
        view_dir: randn([b, 3], device),
        eps: Some(randn([b, cfg.z_dim], device)),
    }
}

fn loss(out: AvatarOutputs) -> Tensor<1> {
    out.vertices.powf_scalar(2.0).mean()
        + out.transforms.powf_scalar(2.0).mean()
        + out.opacity.mean()
        + out.rgb.powf_scalar(2.0).mean()
        + kl_divergence(out.motion.mu, out.motion.logstd)
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn count_params(model: &AvatarModel) -> usize {
    model.num_params()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let preset = args.first().map(String::as_str).unwrap_or("small");
    let b: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let iters: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(5);
    let cfg = AvatarConfig::preset(preset).unwrap_or_else(|e| {
        eprintln!("error: {e}");
        std::process::exit(2)
    });
    let device = Device::flex().autodiff();
    device.seed(0);
    let mconf = AvatarModelConfig::from_avatar(&cfg, 4).unwrap();
    let mut model = mconf.init(&device);
    let mut optim = AdamConfig::new().init();

    println!(
        "preset {preset}: n_prim {} (k {}), m {}, slab {}^2, z_dim {}, n_lights {}, widths {}..{}, batch {b}, {} parameters",
        cfg.n_prim,
        cfg.prim_grid(),
        cfg.m,
        cfg.slab_size(),
        cfg.z_dim,
        cfg.n_lights,
        cfg.decoder_width,
        cfg.decoder_min_width,
        count_params(&model)
    );
    println!(
        "threads: rayon {} (RAYON_NUM_THREADS to change)",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );

    // Per-network forward + backward (autodiff device), then the whole step.
    let mut rows: Vec<(String, Vec<f64>)> = Vec::new();
    let push = |name: &str, v: f64, rows: &mut Vec<(String, Vec<f64>)>| match rows
        .iter_mut()
        .find(|r| r.0 == name)
    {
        Some(r) => r.1.push(v),
        None => rows.push((name.to_string(), vec![v])),
    };
    for it in 0..iters + 1 {
        let warm = it == 0;
        let inp = inputs(&cfg, b, &device);
        let z = randn([b, cfg.z_dim], &device);
        let light = match &inp.light {
            LightInput::Grey(l) => l.clone(),
            LightInput::Rgb(_) => unreachable!(),
        };
        let mut parts: Vec<(&str, f64)> = Vec::new();

        let t = Instant::now();
        let _ = model.encoder.forward(inp.views.clone()).mu.sum().backward();
        parts.push(("encoder fwd+bwd", ms(t)));
        let t = Instant::now();
        let _ = model.mesh.forward(z.clone()).sum().backward();
        parts.push(("mesh decoder fwd+bwd", ms(t)));
        let t = Instant::now();
        let _ = model.transform.forward(z.clone()).sum().backward();
        parts.push(("transform decoder fwd+bwd", ms(t)));
        let t = Instant::now();
        let _ = model.opacity.forward(z.clone()).sum().backward();
        parts.push(("opacity decoder fwd+bwd", ms(t)));
        let t = Instant::now();
        let _ = model
            .appearance
            .forward(z.clone(), light.clone(), inp.view_dir.clone())
            .sum()
            .backward();
        parts.push(("appearance decoder fwd+bwd", ms(t)));

        let t = Instant::now();
        let l = loss(model.forward(inp.clone()));
        let v: f32 = l.clone().into_scalar();
        let t_fwd = ms(t);
        let t = Instant::now();
        let grads = l.backward();
        let t_bwd = ms(t);
        let t = Instant::now();
        let grads = GradientsParams::from_grads(grads, &model);
        model = optim.step(cfg.lr, model, grads);
        let t_adam = ms(t);
        assert!(v.is_finite());
        parts.push(("whole model forward", t_fwd));
        parts.push(("whole model backward", t_bwd));
        parts.push(("Adam step", t_adam));
        parts.push(("forward + backward + Adam", t_fwd + t_bwd + t_adam));

        // Inference (no autodiff).
        let inf = model.clone().valid();
        let dev = Device::flex();
        let t = Instant::now();
        let out = inf.forward(AvatarInputs {
            eps: None,
            ..inputs(&cfg, b, &dev)
        });
        let _: f32 = out.rgb.sum().into_scalar();
        parts.push(("inference forward (no autodiff)", ms(t)));

        if !warm {
            for (n, v) in parts {
                push(n, v, &mut rows);
            }
        }
    }
    println!(
        "{:<34} {:>10} {:>10} {:>10}",
        "(ms, flex, release)", "median", "min", "max"
    );
    for (name, mut v) in rows {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        println!(
            "{:<34} {:>10.1} {:>10.1} {:>10.1}",
            name,
            v[v.len() / 2],
            v[0],
            v[v.len() - 1]
        );
    }
}
