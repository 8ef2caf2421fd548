//! What the examples share: the command line (`[PACKAGE] [--headless]
//! [--frames N] [--out DIR] [--size WxH] [--decode auto|gpu|ort]`), the
//! package path split into an
//! asset folder and a file, and the headless frame loop (each frame waits
//! for the decode of its own inputs, never for a fixed frame count).

use bevy::prelude::*;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use travatar::headless::{CaptureSink, SETTLED_UPDATES, finish_plugins};
use travatar::{Avatar, AvatarPackage, DecodeBackend, DecodeState};

/// Where `cargo xtask demo` exports its avatar.
pub const DEFAULT_PACKAGE: &str = "assets/demo/avatar.travatar";

/// Command-line options.
pub struct Args {
    /// The package.
    pub package: PathBuf,
    /// No window: render frames into PNGs.
    pub headless: bool,
    /// Frames to write.
    pub frames: u32,
    /// Where to write them.
    pub out: PathBuf,
    /// Their size.
    pub size: (u32, u32),
    /// Where the avatar is decoded (`--decode`, default auto).
    pub decode: DecodeBackend,
}

impl Args {
    /// Parses the command line; `name` is the example's name.
    #[allow(
        dead_code,
        reason = "not every example calls it: puppet takes its own options out first"
    )]
    pub fn parse(name: &str) -> Result<Args, String> {
        Args::parse_from(name, std::env::args().skip(1), "")
    }

    /// Parses `args` (the command line without the program name); `usage`
    /// is appended to the usage line (the example's own options).
    pub fn parse_from(
        name: &str,
        args: impl IntoIterator<Item = String>,
        usage: &str,
    ) -> Result<Args, String> {
        let mut a = Args {
            package: PathBuf::from(DEFAULT_PACKAGE),
            headless: false,
            frames: 6,
            out: PathBuf::from(format!("target/{name}")),
            size: (640, 640),
            decode: DecodeBackend::Auto,
        };
        let mut it = args.into_iter();
        while let Some(arg) = it.next() {
            let mut value = |flag: &str| it.next().ok_or(format!("{flag} needs a value"));
            match arg.as_str() {
                "--headless" => a.headless = true,
                "--frames" => {
                    a.frames = value("--frames")?
                        .parse()
                        .map_err(|e| format!("--frames: {e}"))?
                }
                "--out" => a.out = PathBuf::from(value("--out")?),
                "--decode" => a.decode = DecodeBackend::parse(&value("--decode")?)?,
                "--size" => {
                    let v = value("--size")?;
                    let (w, h) = v
                        .split_once('x')
                        .ok_or(format!("--size {v}: expected WxH, e.g. 640x640"))?;
                    a.size = (
                        w.parse().map_err(|e| format!("--size {v}: {e}"))?,
                        h.parse().map_err(|e| format!("--size {v}: {e}"))?,
                    );
                }
                "-h" | "--help" => {
                    return Err(format!(
                        "usage: {name} [PACKAGE] [--headless] [--frames N] [--out DIR] \
                         [--size WxH] [--decode auto|gpu|ort]{usage}"
                    ));
                }
                s if s.starts_with("--") => {
                    return Err(format!("unknown option {s} (see --help)"));
                }
                s => a.package = PathBuf::from(s),
            }
        }
        Ok(a)
    }

    /// The package's folder (the asset folder) and file name, or a message
    /// saying how to get a package.
    pub fn asset_location(&self) -> Result<(PathBuf, String), String> {
        if !self.package.is_file() {
            return Err(format!(
                "no avatar package at {}: export one with `travatar-train export --run RUN \
                 --out {DEFAULT_PACKAGE}` (or `cargo xtask demo`), or pass a package's path, \
                 e.g. tests/data/tiny.travatar",
                self.package.display()
            ));
        }
        let package = std::fs::canonicalize(&self.package).unwrap_or(self.package.clone());
        match (package.parent(), package.file_name()) {
            (Some(d), Some(f)) => Ok((d.to_path_buf(), f.to_string_lossy().into_owned())),
            _ => Err(format!("{}: not a file path", package.display())),
        }
    }
}

/// Renders `args.frames` frames of `app` (which must show one [`Avatar`])
/// into `DIR/<name>_0000.png`, ...: `setup(world, k)` sets frame `k` up,
/// then the app is updated until the avatar's decode of those inputs is
/// applied and the frame is captured. Decodes by `args.decode`; where ONNX
/// Runtime decodes and is missing, the frames show the scene alone (said
/// once); a package that fails to load, or one `--decode gpu` refuses, is
/// an error.
pub fn run_headless(
    mut app: App,
    args: &Args,
    sink: CaptureSink,
    name: &str,
    mut setup: impl FnMut(&mut World, u32) -> String,
) -> Result<(), String> {
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    app.insert_resource(args.decode);
    finish_plugins(&mut app);
    let mut warned = false;
    for k in 0..args.frames {
        let what = setup(app.world_mut(), k);
        let t0 = Instant::now();
        // Updates in a row whose inputs were already decoded.
        let mut settled = 0u32;
        let frame = loop {
            app.update();
            let captured = sink.take();
            let world = app.world_mut();
            let (model, done, on_gpu, error) = {
                let (avatar, state) = world
                    .query::<(&Avatar, Option<&DecodeState>)>()
                    .single(world)
                    .map_err(|e| format!("expected one avatar: {e}"))?;
                (
                    avatar.package.clone(),
                    state.is_some_and(DecodeState::is_current),
                    state.is_some_and(|s| s.backend == Some(DecodeBackend::Gpu)),
                    state.and_then(|s| s.error().map(str::to_string)),
                )
            };
            if args.decode == DecodeBackend::Gpu
                && let Some(e) = error
            {
                return Err(format!("--decode gpu: {e}"));
            }
            if let Some(bevy::asset::LoadState::Failed(e)) =
                world.resource::<AssetServer>().get_load_state(&model)
            {
                return Err(format!("the package did not load: {e}"));
            }
            // ONNX Runtime missing matters only where it decodes.
            let no_decoder = world
                .resource::<Assets<AvatarPackage>>()
                .get(&model)
                .and_then(|m| m.decoder.as_ref().err().cloned())
                .filter(|_| !on_gpu && args.decode != DecodeBackend::Gpu);
            if let Some(why) = &no_decoder
                && !warned
            {
                eprintln!("cannot decode the avatar ({why}): the frames show the scene only");
                warned = true;
            }
            settled = if done { settled + 1 } else { 0 };
            if let Some(f) = captured
                && ((settled >= SETTLED_UPDATES && f.avatar_draws > 0) || no_decoder.is_some())
            {
                break f;
            }
            if t0.elapsed() > Duration::from_secs(120) {
                return Err(format!("frame {k}: no decoded frame after 120 s"));
            }
        };
        let path = args.out.join(format!("{name}_{k:04}.png"));
        frame.save_png(&path).map_err(|e| e.to_string())?;
        println!(
            "{} ({what}; {} avatar draws)",
            path.display(),
            frame.avatar_draws
        );
    }
    Ok(())
}

/// The orbit camera's state: it looks at `target` from `distance` metres.
#[derive(Component, Clone, Copy, Debug)]
pub struct Orbit {
    /// Turn about +y, radians.
    pub yaw: f32,
    /// Elevation, radians.
    pub pitch: f32,
    /// Metres from the target.
    pub distance: f32,
    /// The point looked at.
    pub target: Vec3,
}

impl Orbit {
    /// The camera transform.
    pub fn transform(&self) -> Transform {
        let rot = Quat::from_euler(EulerRot::YXZ, self.yaw, self.pitch, 0.0);
        Transform::from_translation(self.target + rot * Vec3::new(0.0, 0.0, self.distance))
            .looking_at(self.target, Vec3::Y)
    }
}

/// Arrow keys orbit, `W`/`S` zoom.
#[cfg(feature = "window")]
pub fn orbit_keys(
    input: Res<ButtonInput<KeyCode>>,
    time: Res<Time>,
    mut orbits: Query<&mut Orbit>,
) {
    let dt = time.delta_secs();
    let axis =
        |a: KeyCode, b: KeyCode| input.pressed(a) as i32 as f32 - input.pressed(b) as i32 as f32;
    for mut o in &mut orbits {
        o.yaw += 1.5 * dt * axis(KeyCode::ArrowLeft, KeyCode::ArrowRight);
        o.pitch = (o.pitch + dt * axis(KeyCode::ArrowDown, KeyCode::ArrowUp)).clamp(-1.4, 1.4);
        o.distance = (o.distance * (1.0 - dt * axis(KeyCode::KeyW, KeyCode::KeyS))).clamp(0.2, 5.0);
    }
}
