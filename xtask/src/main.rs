//! `cargo xtask`: set-up and the project's top-level jobs.
//!
//! - `cargo xtask test [ARGS...]`: checks for what the test suite needs,
//!   installs what is missing where it can (Debian packages as root; the ONNX
//!   Runtime library from PyPI's `onnxruntime` wheel into `target/onnxruntime/`),
//!   says exactly what to install where it cannot, then runs the whole suite
//!   (`cargo test --workspace ARGS...`), the feature jobs of `setup.rs` (the
//!   plugin's unit tests with the `webcam` feature, the trainer's wgpu tests
//!   on lavapipe, a type-check of the trainer's `cuda` feature), then
//!   the windowed check
//!   (`windowed.rs`: the puppet example in a window under Xvfb, its
//!   screenshot showing the avatar).
//! - `cargo xtask demo [--headless] [--out DIR] [--frames N]`: the main job on
//!   the shipped default (the demo avatar relit by each shipped map and
//!   animated by the shipped clip; PNGs and a contact sheet where there is no
//!   window).
//! - `cargo xtask layers`: checks that no module imports a module that
//!   imports it back (`layers.rs`); `cargo xtask test` runs it first.
//! - `cargo xtask ablation [--preset small|tiny] [--iters N] [--jobs J]
//!   [--out DIR]`: the paper's Table 2 on the synthetic subject (captures,
//!   the five fits, eval, a Markdown table).
//! - `cargo xtask fuzz [--seconds N] [--seed S]`: the fuzz-style
//!   parser tests of travatar-core in release, N seconds per parser (`fuzz.rs`).

mod ablation;
mod demo;
mod fuzz;
mod layers;
mod setup;
mod windowed;

use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("test") => layers::run(&[])
            .and_then(|()| setup::test(&args[1..]))
            .and_then(|s| windowed::check(&s)),
        Some("demo") => demo::run(&args[1..]),
        Some("ablation") => ablation::run(&args[1..]),
        Some("layers") => layers::run(&args[1..]),
        Some("fuzz") => fuzz::run(&args[1..]),
        Some("setup") => setup::install().map(|_| ()),
        _ => {
            eprintln!(
                "usage: cargo xtask <command>\n\n\
                 commands:\n  \
                 test [ARGS...]   install what the tests need, then cargo test --workspace ARGS...\n  \
                 demo [--headless] [--out DIR] [--frames N]  the demo avatar relit and animated (PNGs under target/demo/)\n  \
                 ablation [--preset small|tiny] [--iters N] [--jobs J] [--out DIR]\n                  \
                 the paper's Table 2 on the synthetic subject (target/ablation/table.md)\n  \
                 fuzz [--seconds N] [--seed S]  fuzz-style parser tests, N s per parser (release)\n  \
                 layers           check that no module imports a module that imports it back\n  \
                 setup            only install what the tests need"
            );
            return ExitCode::from(2);
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
