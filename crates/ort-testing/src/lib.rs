//! The ONNX Runtime of the workspace's tests: the library from
//! `ORT_DYLIB_PATH` (ort's `load-dynamic`; `cargo xtask test` installs it
//! under `target/onnxruntime/` and sets the variable), loaded once per test
//! binary.
//!
//! Without the library a test that asks [`runtime`] (or [`require`]) prints a note and
//! passes, unless `TRAVATAR_REQUIRE_ORT=1` (set by `cargo xtask test`),
//! where it fails saying what is missing.

use ort::environment::Environment;
use ort::session::Session;
use std::path::PathBuf;
use std::sync::OnceLock;

/// The ONNX Runtime environment, or why there is none.
pub fn environment() -> Result<&'static Environment, String> {
    static ENV: OnceLock<Result<Environment, String>> = OnceLock::new();
    ENV.get_or_init(|| {
        let path = std::env::var_os("ORT_DYLIB_PATH")
            .map(PathBuf::from)
            .ok_or_else(|| {
                "ORT_DYLIB_PATH is not set: point it at libonnxruntime.so.1.31.x \
                 (`cargo xtask test` installs it under target/onnxruntime/)"
                    .to_string()
            })?;
        // ort panics when the file is missing: check first.
        if !path.is_file() {
            return Err(format!(
                "ORT_DYLIB_PATH={} is not a file (run `cargo xtask test`, which installs the \
                 ONNX Runtime library, or fix the path)",
                path.display()
            ));
        }
        ort::init_from(&path)
            .map_err(|e| format!("loading ONNX Runtime from {}: {e}", path.display()))?
            .with_name("travatar-tests")
            .build()
            .map_err(|e| format!("creating the ONNX Runtime environment: {e}"))
    })
    .as_ref()
    .map_err(Clone::clone)
}

/// The environment for `test`, or `None` after printing why (panicking
/// instead when `TRAVATAR_REQUIRE_ORT=1`).
pub fn runtime(test: &str) -> Option<&'static Environment> {
    require(test, environment())
}

/// The tests' policy for a missing ONNX Runtime: `loaded` (an environment
/// from this crate or the plugin's own loader), or `None` after printing
/// why `test` is skipped; a panic instead when `TRAVATAR_REQUIRE_ORT=1`
/// (set by `cargo xtask test`).
pub fn require<T>(test: &str, loaded: Result<T, String>) -> Option<T> {
    match loaded {
        Ok(env) => Some(env),
        Err(why) => {
            if std::env::var("TRAVATAR_REQUIRE_ORT").is_ok_and(|v| v == "1") {
                panic!("{test}: ONNX Runtime is required (TRAVATAR_REQUIRE_ORT=1): {why}");
            }
            eprintln!("note: skipping {test}: {why}");
            None
        }
    }
}

/// A one-thread session of the model `bytes` (panics when ONNX Runtime
/// refuses it: the tests' models must load).
pub fn session(env: &Environment, bytes: &[u8]) -> Session {
    Session::builder(env)
        .expect("session builder")
        .with_intra_threads(1)
        .expect("intra threads")
        .commit_from_memory(bytes)
        .expect("ONNX Runtime accepts the model")
}
