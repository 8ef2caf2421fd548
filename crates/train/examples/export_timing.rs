//! Times the export of a randomly initialised model to a package and the
//! decode of `decoders.onnx` in ONNX Runtime, against burn's decode (flex):
//! `ORT_DYLIB_PATH=... cargo run --release -p travatar-train --example
//! export_timing [-- PRESET... ]` (defaults: tiny small). Prints a table and
//! the largest relative difference of each output, burn vs ONNX Runtime.

use burn::prelude::*;
use burn::tensor::{Distribution, TensorData};
use ort::session::Session;
use ort::value::Tensor as OrtTensor;
use std::time::Instant;
use travatar_core::config::AvatarConfig;
use travatar_core::mesh::procedural;
use travatar_core::package::*;
use travatar_core::primitives::PrimitiveLayout;
use travatar_core::rig::stage::fibonacci_sphere;
use travatar_train::export::*;
use travatar_train::model::*;

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec_as::<f32>().unwrap()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn rel(a: &[f32], b: &[f32]) -> f64 {
    let num = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() as f64)
        .fold(0.0, f64::max);
    num / b.iter().map(|y| y.abs() as f64).fold(0.0, f64::max)
}

fn main() {
    let mut presets: Vec<String> = std::env::args().skip(1).collect();
    if presets.is_empty() {
        presets = vec!["tiny".into(), "small".into()];
    }
    let Some(lib) =
        std::env::var_os("ORT_DYLIB_PATH").filter(|p| std::path::Path::new(p).is_file())
    else {
        eprintln!("error: set ORT_DYLIB_PATH to libonnxruntime.so.1.31.x");
        std::process::exit(2);
    };
    let env = ort::init_from(&lib).unwrap().build().unwrap();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("{threads} threads; times in ms (median)");
    println!(
        "| preset | params | build package | write zip | zip MB | ORT session | ORT B=1 | ORT B=3 | burn B=1 |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut errors = Vec::new();
    for preset in &presets {
        let mut cfg = AvatarConfig::preset(preset).unwrap();
        // A procedural head with about n_mesh vertices ((rings+1)(segments+1)).
        let mesh = if cfg.n_mesh >= 2000 {
            procedural::head(39, 49)
        } else {
            procedural::head(6, 8)
        };
        cfg.n_mesh = mesh.n_vertices();
        let device = Device::flex();
        device.seed(0);
        let t: Vec<f32> = mesh
            .positions
            .iter()
            .flat_map(|p| (*p / cfg.volradius_mm).to_array())
            .collect();
        let model = AvatarModelConfig::from_avatar(&cfg, 1)
            .unwrap()
            .init(&device)
            .with_template(Tensor::from_data(
                TensorData::new(t, [cfg.n_mesh, 3]),
                &device,
            ));
        let params = model.num_params();
        let layout = PrimitiveLayout::new(&mesh, cfg.prim_grid()).unwrap();
        let dirs: Vec<_> = fibonacci_sphere(cfg.n_lights)
            .iter()
            .map(|d| d.as_vec3())
            .collect();
        let ones = vec![1.0f32; cfg.n_lights];
        let spec = ExportSpec {
            config: &cfg,
            layout: &layout,
            template: &mesh,
            lights: Lights::from_directions(&dirs),
            light_scale: LightScale::from_light_vectors([&ones[..]]).unwrap(),
            provenance: Provenance {
                dataset: "none (random weights)".into(),
                ..Default::default()
            },
            expression_bank: vec![],
            expression: None,
        };
        let t0 = Instant::now();
        let package = build_package(&model, &spec).unwrap();
        let build_ms = t0.elapsed().as_secs_f64() * 1e3;
        let out = std::env::temp_dir().join(format!("export-timing-{preset}.travatar"));
        let t0 = Instant::now();
        package.write(&out, PackageForm::Zip).unwrap();
        let write_ms = t0.elapsed().as_secs_f64() * 1e3;
        let zip_mb = std::fs::metadata(&out).unwrap().len() as f64 / 1e6;
        let _ = std::fs::remove_file(&out);

        let t0 = Instant::now();
        let mut session = Session::builder(&env)
            .unwrap()
            .with_intra_threads(threads)
            .unwrap()
            .commit_from_memory(&package.decoders)
            .unwrap();
        let session_ms = t0.elapsed().as_secs_f64() * 1e3;

        let mut ort_ms = [0.0; 2];
        let mut last = None;
        for (slot, b) in [1usize, 3].into_iter().enumerate() {
            let z = values(Tensor::<2>::random(
                [b, cfg.z_dim],
                Distribution::Normal(0.0, 1.0),
                &device,
            ));
            let l = values(Tensor::<2>::random(
                [b, cfg.n_lights],
                Distribution::Uniform(0.0, 1.0),
                &device,
            ));
            let d: Vec<f32> = (0..b).flat_map(|_| [0.0f32, 0.0, 1.0]).collect();
            let mut times = vec![];
            for _ in 0..7 {
                let feed = ort::inputs![
                    "z" => OrtTensor::from_array(([b as i64, cfg.z_dim as i64], z.clone())).unwrap(),
                    "light" => OrtTensor::from_array(([b as i64, cfg.n_lights as i64], l.clone())).unwrap(),
                    "view_dir" => OrtTensor::from_array(([b as i64, 3], d.clone())).unwrap(),
                ];
                let t0 = Instant::now();
                let outs = session.run(feed).unwrap();
                times.push(t0.elapsed().as_secs_f64() * 1e3);
                if b == 1 {
                    let get = |n: &str| -> Vec<f32> {
                        outs[n]
                            .try_extract_array::<f32>()
                            .unwrap()
                            .iter()
                            .copied()
                            .collect()
                    };
                    last = Some((
                        z.clone(),
                        l.clone(),
                        d.clone(),
                        [
                            get("vertices"),
                            get("transforms"),
                            get("opacity"),
                            get("rgb"),
                        ],
                    ));
                }
            }
            ort_ms[slot] = median(times);
        }

        // burn, batch 1, the same inputs; outputs in the package's layouts.
        let (z, l, d, onnx) = last.unwrap();
        let zt = Tensor::<2>::from_data(TensorData::new(z, [1, cfg.z_dim]), &device);
        let lt = Tensor::<2>::from_data(TensorData::new(l, [1, cfg.n_lights]), &device);
        let dt = Tensor::<2>::from_data(TensorData::new(d, [1, 3]), &device);
        let mut times = vec![];
        let mut burn = None;
        for _ in 0..5 {
            let t0 = Instant::now();
            let v = model.mesh.forward(zt.clone()) + model.template.clone().unsqueeze_dim::<3>(0);
            let (t, o, rgb) = model.decode(zt.clone(), LightInput::Grey(lt.clone()), dt.clone());
            let [_, v3, n] = rgb.dims();
            let o = o.swap_dims(1, 2);
            let rgb = rgb.reshape([1, 3, v3 / 3, n]).permute([0, 3, 2, 1]);
            let outs = [values(v), values(t), values(o), values(rgb)];
            times.push(t0.elapsed().as_secs_f64() * 1e3);
            burn = Some(outs);
        }
        let burn_ms = median(times);
        let burn = burn.unwrap();
        for (i, name) in ["vertices", "transforms", "opacity", "rgb"]
            .iter()
            .enumerate()
        {
            errors.push(format!(
                "{preset} {name}: max relative error (burn vs ORT) {:.2e}",
                rel(&onnx[i], &burn[i])
            ));
        }
        println!(
            "| {preset} | {:.2} M | {build_ms:.1} | {write_ms:.1} | {zip_mb:.2} | {session_ms:.1} | {:.2} | {:.2} | {burn_ms:.2} |",
            params as f64 / 1e6,
            ort_ms[0],
            ort_ms[1]
        );
    }
    for e in errors {
        println!("{e}");
    }
}
