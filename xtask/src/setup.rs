//! Installing what the test suite needs, and running it.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The ONNX Runtime release the project is built against (ort's `api-31`).
const ORT_VERSION: &str = "1.31.1";

/// Debian packages the tests need: the Vulkan loader and Mesa's software
/// driver (lavapipe) for rendering, ffmpeg for the face tracker's video
/// source (`travatar-capture track --video`), libclang for building the
/// `webcam` feature (nokhwa's V4L2 bindings).
const APT_PACKAGES: &[&str] = &[
    "libvulkan1",
    "mesa-vulkan-drivers",
    "ffmpeg",
    "libclang1-14",
];

/// Debian packages of the windowed check (`windowed.rs`): a virtual X
/// server and the X11 libraries winit loads at run time.
pub const WINDOW_PACKAGES: &[&str] = &[
    "xvfb",
    "xauth",
    "libxkbcommon-x11-0",
    "libxcursor1",
    "libxrandr2",
    "libxi6",
];

/// What the set-up found or installed.
pub struct Setup {
    /// Path of `libonnxruntime.so.*`.
    pub onnxruntime: PathBuf,
}

/// The workspace root (the parent of this crate's folder).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives in the workspace")
        .to_path_buf()
}

/// The cargo target folder in use.
pub fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target"))
}

/// Installs what is missing, or says exactly what to install.
pub fn install() -> Result<Setup> {
    if let Some(missing) = install_apt(APT_PACKAGES)? {
        bail!(
            "missing Debian packages: run `sudo apt-get install -y {}`, then run this again",
            missing.join(" ")
        );
    }
    let onnxruntime = install_onnxruntime()?;
    eprintln!("xtask: ONNX Runtime library: {}", onnxruntime.display());
    Ok(Setup { onnxruntime })
}

/// The feature builds run after the workspace suite, so that none of them
/// can rot unseen: cargo's arguments, extra environment, and why.
type FeatureJob = (
    &'static [&'static str],
    &'static [(&'static str, &'static str)],
    &'static str,
);

/// What `cargo xtask test` builds and runs after the workspace suite.
const FEATURE_JOBS: &[FeatureJob] = &[
    (
        &["test", "-p", "travatar", "--features", "webcam", "--lib"],
        &[],
        "the webcam feature; no camera exists here, the drive's capture loop \
         is tested on frames from files by the suite",
    ),
    (
        &[
            "test",
            "-p",
            "travatar-train",
            "--features",
            "wgpu",
            "--test",
            "gpu_march",
            "--test",
            "fit_wgpu",
        ],
        &[],
        "the trainer on burn's wgpu backend over lavapipe: the GPU march op \
         against the core's marcher, a wgpu fit against the CPU's",
    ),
    (
        &["check", "-p", "travatar-train", "--features", "cuda"],
        // cubecl-cuda 0.11 builds tracel-llvm-bundler, whose build script
        // downloads an LLVM bundle from GitHub; it skips that under DOCS_RS
        // (which the check does not need: it links nothing).
        &[("DOCS_RS", "1")],
        "the trainer's cuda feature, type-checked only: building it downloads \
         LLVM at build time, which this machine cannot",
    ),
];

/// Set-up, then `cargo test --workspace ARGS...` with the environment the
/// tests need; the set-up, for what runs after the suite.
pub fn test(args: &[String]) -> Result<Setup> {
    let setup = install()?;
    let mut cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    cmd.current_dir(root())
        .args(["test", "--workspace"])
        .args(args);
    configure(&mut cmd, &setup)?;
    eprintln!("xtask: running cargo test --workspace {}", args.join(" "));
    let status = cmd.status().context("running cargo test")?;
    if !status.success() {
        bail!("the test suite failed ({status})");
    }
    for (args, env, why) in FEATURE_JOBS {
        let mut cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
        cmd.current_dir(root())
            .args(*args)
            .envs(env.iter().copied());
        configure(&mut cmd, &setup)?;
        eprintln!("xtask: running cargo {} ({why})", args.join(" "));
        let status = cmd
            .status()
            .with_context(|| format!("running cargo {}", args.join(" ")))?;
        if !status.success() {
            bail!("cargo {} failed ({status})", args.join(" "));
        }
    }
    Ok(setup)
}

/// Environment shared by every job: the ONNX Runtime library for ort's
/// load-dynamic (and `TRAVATAR_REQUIRE_ORT=1`, so that tests needing it fail
/// instead of skipping), and a writable XDG_RUNTIME_DIR for Vulkan.
pub fn configure(cmd: &mut Command, setup: &Setup) -> Result<()> {
    cmd.env("ORT_DYLIB_PATH", &setup.onnxruntime);
    cmd.env("TRAVATAR_REQUIRE_ORT", "1");
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        let dir = target_dir().join("xdg-runtime");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700))?;
        }
        cmd.env("XDG_RUNTIME_DIR", dir);
    }
    Ok(())
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

fn dpkg_installed(pkg: &str) -> bool {
    Command::new("dpkg-query")
        .args(["-W", "-f=${Status}", pkg])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).contains("install ok installed"))
        .unwrap_or(false)
}

/// Installs those of `packages` that are missing when root; `Some(missing)`
/// when some are missing and this is not root (nothing is installed), `None`
/// when all are there (or this is not a Debian system, said once).
pub fn install_apt(packages: &[&str]) -> Result<Option<Vec<String>>> {
    if Command::new("dpkg-query")
        .arg("--version")
        .output()
        .is_err()
    {
        eprintln!(
            "xtask: not a Debian system: make sure the Vulkan loader and a Vulkan driver \
             (Mesa's lavapipe for software rendering) are installed"
        );
        return Ok(None);
    }
    let missing: Vec<&str> = packages
        .iter()
        .copied()
        .filter(|p| !dpkg_installed(p))
        .collect();
    if missing.is_empty() {
        return Ok(None);
    }
    if !is_root() {
        return Ok(Some(missing.iter().map(|s| s.to_string()).collect()));
    }
    eprintln!("xtask: installing {}", missing.join(" "));
    let update = Command::new("apt-get")
        .args(["update", "-q"])
        .status()
        .context("running apt-get update")?;
    if !update.success() {
        bail!(
            "apt-get update failed; install {} by hand",
            missing.join(" ")
        );
    }
    let status = Command::new("apt-get")
        .args(["install", "-y", "-q", "--no-install-recommends"])
        .args(&missing)
        .env("DEBIAN_FRONTEND", "noninteractive")
        .status()
        .context("running apt-get install")?;
    if !status.success() {
        bail!("apt-get install {} failed", missing.join(" "));
    }
    Ok(None)
}

/// The ONNX Runtime shared library, taken from PyPI's `onnxruntime` wheel into
/// `target/onnxruntime/`. `ORT_DYLIB_PATH`, when set to an existing file, wins.
fn install_onnxruntime() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from) {
        if p.is_file() {
            return Ok(p);
        }
        eprintln!(
            "xtask: ORT_DYLIB_PATH={} does not exist; installing the library instead",
            p.display()
        );
    }
    let dir = target_dir().join("onnxruntime");
    let lib = dir.join(format!("libonnxruntime.so.{ORT_VERSION}"));
    if lib.is_file() {
        return Ok(lib);
    }
    let python = ["python3", "python"]
        .into_iter()
        .find(|p| Command::new(p).arg("--version").output().is_ok())
        .context("the ONNX Runtime library comes from PyPI's onnxruntime wheel, which needs python3 with pip: install python3 and python3-pip")?;
    let wheels = dir.join("wheel");
    std::fs::create_dir_all(&wheels).with_context(|| format!("creating {}", wheels.display()))?;
    eprintln!("xtask: downloading onnxruntime=={ORT_VERSION} from PyPI (the library only)");
    let status = Command::new(python)
        .args([
            "-m",
            "pip",
            "download",
            "--quiet",
            "--no-deps",
            "--only-binary=:all:",
            "--dest",
        ])
        .arg(&wheels)
        .arg(format!("onnxruntime=={ORT_VERSION}"))
        .status()
        .context("running pip download")?;
    if !status.success() {
        bail!(
            "could not download onnxruntime=={ORT_VERSION} with pip; install it by hand \
             (`pip install onnxruntime=={ORT_VERSION}`) and set ORT_DYLIB_PATH to its capi/libonnxruntime.so.{ORT_VERSION}"
        );
    }
    let extract = format!(
        "import glob,sys,zipfile\n\
         w=sorted(glob.glob(sys.argv[1]+'/onnxruntime-{ORT_VERSION}-*.whl'))\n\
         assert w, 'no onnxruntime wheel downloaded'\n\
         z=zipfile.ZipFile(w[-1])\n\
         n=[m for m in z.namelist() if m.endswith('capi/libonnxruntime.so.{ORT_VERSION}')]\n\
         assert n, 'the wheel has no libonnxruntime.so.{ORT_VERSION}'\n\
         open(sys.argv[2]+'.part','wb').write(z.read(n[0]))\n"
    );
    let status = Command::new(python)
        .args(["-c", &extract])
        .arg(&wheels)
        .arg(&lib)
        .status()
        .context("extracting the library from the wheel")?;
    if !status.success() {
        bail!(
            "could not extract libonnxruntime.so.{ORT_VERSION} from the wheel in {}",
            wheels.display()
        );
    }
    std::fs::rename(
        lib.with_extension(format!(
            "{}.part",
            lib.extension().unwrap().to_string_lossy()
        )),
        &lib,
    )
    .or_else(|_| std::fs::rename(format!("{}.part", lib.display()), &lib))
    .with_context(|| format!("moving the library to {}", lib.display()))?;
    std::fs::remove_dir_all(&wheels).ok();
    Ok(lib)
}
