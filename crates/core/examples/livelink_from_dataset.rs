//! Turns a dataset's ground-truth `blendshapes.csv` (and the frame times and
//! head poses of its `frames.jsonl`) into a Live Link Face CSV.
//!
//! ```text
//! cargo run -p travatar-core --example livelink_from_dataset -- DATASET OUT.csv [FPS]
//! ```
//!
//! FPS (default 60) is the rate the clip is resampled at.

use std::path::PathBuf;
use std::process::ExitCode;
use travatar_core::dataset::Dataset;
use travatar_core::drive::livelink_csv::from_dataset_blendshapes;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 || args.len() > 3 || args[0].starts_with('-') {
        eprintln!("usage: livelink_from_dataset DATASET OUT.csv [FPS]");
        return ExitCode::from(2);
    }
    let fps: f64 = match args.get(2).map(|s| s.parse()) {
        None => 60.0,
        Some(Ok(f)) => f,
        Some(Err(_)) => {
            eprintln!("FPS {:?} is not a number", args[2]);
            return ExitCode::from(2);
        }
    };
    let run = || -> travatar_core::Result<String> {
        let ds = Dataset::open(&PathBuf::from(&args[0]))?;
        let b = ds.blendshapes().ok_or_else(|| {
            travatar_core::Error::invalid(format!("{}: no blendshapes.csv", args[0]))
        })?;
        let clip = from_dataset_blendshapes(b, ds.frames(), fps)?;
        for w in clip.warnings() {
            eprintln!("warning: {w}");
        }
        let out = PathBuf::from(&args[1]);
        clip.write(&out)?;
        Ok(format!(
            "wrote {}: {} rows at {fps} fps, {:.3} s",
            out.display(),
            clip.len(),
            clip.duration()
        ))
    };
    match run() {
        Ok(m) => {
            println!("{m}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
