//! Decode time per frame of avatar packages: ONNX Runtime inference (grey
//! light, a batch of 1; colour light, a batch of 3) and the composition of
//! the primitives and voxels the marcher takes, as the decoding plugin does
//! them on its task pool. Prints one table row per package and light mode.
//!
//! ```text
//! cargo run --release --example bench_decode -- PACKAGE... [--iters N] [--threads T]
//! ```
//!
//! The dev profile measures the same (inference runs in the ONNX Runtime
//! library, composition in `travatar-core`, which the dev profile
//! optimises) and spares a release build of Bevy. Needs `ORT_DYLIB_PATH`.

use bevy::math::{Mat3, Vec3};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use travatar::core::package::Package;
use travatar::decode::compose_frame;
use travatar::error::report;
use travatar::runtime::{DecodeInput, Decoder, LightInput, check_package};

struct Options {
    packages: Vec<PathBuf>,
    iters: usize,
    threads: usize,
}

fn parse() -> Result<Options, String> {
    let mut o = Options {
        packages: Vec::new(),
        iters: 50,
        threads: 2,
    };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut num = |flag: &str| -> Result<usize, String> {
            it.next()
                .ok_or(format!("{flag} needs a value"))?
                .parse()
                .map_err(|e| format!("{flag}: {e}"))
        };
        match a.as_str() {
            "--iters" => o.iters = num("--iters")?.max(1),
            "--threads" => o.threads = num("--threads")?.max(1),
            "-h" | "--help" => {
                return Err("usage: bench_decode PACKAGE... [--iters N] [--threads T]".into());
            }
            s if s.starts_with("--") => return Err(format!("unknown option {s}")),
            s => o.packages.push(PathBuf::from(s)),
        }
    }
    if o.packages.is_empty() {
        return Err("give one or more .travatar packages (e.g. tests/data/tiny.travatar)".into());
    }
    Ok(o)
}

/// Mean, median and 95th percentile, milliseconds.
fn stats(mut t: Vec<Duration>) -> (f64, f64, f64) {
    t.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let mean = t.iter().map(|d| ms(*d)).sum::<f64>() / t.len() as f64;
    let p = |q: f64| ms(t[((t.len() - 1) as f64 * q).round() as usize]);
    (mean, p(0.5), p(0.95))
}

fn bench(path: &Path, o: &Options) -> Result<Vec<String>, String> {
    let package = Package::read(path).map_err(|e| report(&e))?;
    check_package(&package).map_err(|e| format!("{}: {e}", path.display()))?;
    let m = &package.manifest;
    let c = &m.config;
    let t0 = Instant::now();
    let decoder = Decoder::new(&package.decoders, m, o.threads).map_err(|e| e.to_string())?;
    let session_ms = t0.elapsed().as_secs_f64() * 1e3;
    let n = c.n_lights;
    let grey = vec![m.light_scale.uniform_radiance(n); n];
    let lights = [
        ("grey B=1", LightInput::Grey(grey.clone())),
        (
            "rgb B=3",
            LightInput::Rgb([
                grey.clone(),
                grey.iter().map(|v| 0.8 * v).collect(),
                grey.iter().map(|v| 0.6 * v).collect(),
            ]),
        ),
    ];
    let z = m
        .expression_bank
        .first()
        .map_or(vec![0.0; c.z_dim], |e| e.z.clone());
    let mut rows = Vec::new();
    for (mode, light) in lights {
        let (mut infer, mut compose) = (Vec::new(), Vec::new());
        for k in 0..o.iters + 3 {
            let a = 0.3 * (k as f32 * 0.1).sin();
            let input = DecodeInput {
                z: z.clone(),
                light: light.clone(),
                view_dir: Vec3::new(a.sin(), 0.0, a.cos()).to_array(),
            };
            let t = Instant::now();
            let out = decoder.run(&input).map_err(|e| e.to_string())?;
            let t_infer = t.elapsed();
            let t = Instant::now();
            compose_frame(
                &m.layout,
                c.m,
                c.volradius_mm,
                m.light_scale.display_gain_or_one(),
                &out,
                Mat3::IDENTITY,
                Vec3::ZERO,
            )
            .map_err(|e| report(&e))?;
            // The first iterations warm ONNX Runtime up.
            if k >= 3 {
                infer.push(t_infer);
                compose.push(t.elapsed());
            }
        }
        let (im, i50, i95) = stats(infer);
        let (cm, _, _) = stats(compose);
        rows.push(format!(
            "| {} | {}x{}, m {} | {mode} | {session_ms:.1} | {im:.2} | {i50:.2} | {i95:.2} | {cm:.2} | {:.2} |",
            path.display(),
            c.n_prim,
            c.n_mesh,
            c.m,
            im + cm
        ));
    }
    Ok(rows)
}

fn main() -> ExitCode {
    let o = match parse() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("bench_decode: {e}");
            return ExitCode::from(2);
        }
    };
    println!(
        "ONNX Runtime, {} intra-op threads, {} timed decodes each (after 3 warm-up)\n",
        o.threads, o.iters
    );
    println!(
        "| package | prims x verts, m | light | session ms | infer mean ms | median | p95 | compose ms | total ms |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut failed = false;
    for p in &o.packages {
        match bench(p, &o) {
            Ok(rows) => rows.iter().for_each(|r| println!("{r}")),
            Err(e) => {
                eprintln!("bench_decode: {}: {e}", p.display());
                failed = true;
            }
        }
    }
    if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
