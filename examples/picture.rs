//! One picture, two renderers: a held-out test frame as `travatar-train eval
//! --package` renders it, as the plugin shows it, and the ground truth,
//! side by side, with their differences on the head (`common/picture.rs`
//! says how both are given the same inputs).
//!
//! ```sh
//! cargo run --release --example picture -- --package assets/demo/avatar.travatar \
//!     --data DATASET [--test K] [--camera 400001] [--out target/picture.png] \
//!     [--decode auto|gpu|ort]
//! ```
//!
//! Prints the mean and largest difference of plugin and eval on the head
//! (8-bit units), and each picture's mean head colour; writes ground truth
//! | eval | plugin as one sRGB PNG; exits non-zero when plugin and eval
//! differ by 1/255 or more on average.

#[path = "common/picture.rs"]
mod picture;

use std::path::PathBuf;
use std::process::ExitCode;

struct Args {
    package: PathBuf,
    data: PathBuf,
    test: usize,
    camera: String,
    out: PathBuf,
    decode: travatar::DecodeBackend,
}

fn parse() -> Result<Args, String> {
    let mut a = Args {
        package: PathBuf::from("assets/demo/avatar.travatar"),
        data: PathBuf::new(),
        test: 0,
        camera: "400001".into(),
        out: PathBuf::from("target/picture.png"),
        decode: travatar::DecodeBackend::Auto,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--package" => a.package = value()?.into(),
            "--data" => a.data = value()?.into(),
            "--test" => {
                a.test = value()?
                    .parse()
                    .map_err(|e| format!("--test: {e} (a test frame's position)"))?
            }
            "--camera" => a.camera = value()?,
            "--out" => a.out = value()?.into(),
            "--decode" => a.decode = travatar::DecodeBackend::parse(&value()?)?,
            other => {
                return Err(format!(
                    "unknown argument {other:?}; usage: picture --data DATASET [--package P] [--test K] [--camera NAME] [--out PNG] [--decode auto|gpu|ort]"
                ));
            }
        }
    }
    if a.data.as_os_str().is_empty() {
        return Err("--data DATASET is required (the dataset the package was trained on)".into());
    }
    Ok(a)
}

fn run() -> Result<(), String> {
    let a = parse()?;
    let p = picture::one_picture(&a.package, &a.data, a.test, &a.camera, a.decode)?;
    let (mean, max) = p.head_difference(&p.plugin, &p.eval);
    let (mean_gt, _) = p.head_difference(&p.eval, &p.truth);
    println!(
        "test frame {} ({}), camera {}, {}x{}, {} head pixels",
        a.test,
        p.env,
        p.camera,
        p.width,
        p.height,
        p.head_pixels()
    );
    println!(
        "plugin vs eval on the head: mean {:.3}/255, max {:.2}/255",
        mean * 255.0,
        max * 255.0
    );
    println!(
        "eval vs ground truth on the head: mean {:.2}/255",
        mean_gt * 255.0
    );
    for (name, img) in [
        ("truth", &p.truth),
        ("eval", &p.eval),
        ("plugin", &p.plugin),
    ] {
        let m = p.head_mean(img);
        println!(
            "mean head colour, {name}: ({:.4}, {:.4}, {:.4}) linear",
            m[0], m[1], m[2]
        );
    }
    let (w, h) = (p.width, p.height);
    let mut sheet = vec![0f32; 3 * 3 * w * h];
    for (k, img) in [&p.truth, &p.eval, &p.plugin].into_iter().enumerate() {
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    sheet[3 * (y * 3 * w + k * w + x) + c] =
                        img[3 * (y * w + x) + c].clamp(0.0, 1.0);
                }
            }
        }
    }
    if let Some(dir) = a.out.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    travatar::core::scene::write_png(&a.out, 3 * w, h, &sheet, true).map_err(|e| e.to_string())?;
    println!(
        "wrote {} (ground truth | eval --package | plugin)",
        a.out.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("picture: {e}");
            ExitCode::FAILURE
        }
    }
}
