//! An avatar puppeteered by Live Link Face (a recorded CSV clip, looping, or
//! the iPhone app's live UDP stream) or by the face tracker on a video file
//! or an image folder (`--video FILE`, `--images DIR`: `VideoDrive`, the
//! shipped MediaPipe models; a video needs `ffmpeg` on PATH), under an HDR
//! environment map shown
//! as the camera's skybox and lighting the avatar through it, as in the
//! relight example.
//!
//! ```text
//! cargo run --example puppet --features window -- [PACKAGE] [--csv FILE | --udp PORT | --video FILE | --images DIR] [--env MAP.exr]
//! cargo run --example puppet --features window,webcam -- [PACKAGE] --webcam [INDEX]
//! cargo run --example puppet -- [PACKAGE] [--csv FILE | --udp PORT | --video FILE | --images DIR] [--env MAP.exr] --headless [--frames N] [--out DIR] [--size WxH]
//! cargo run --example puppet -- [PACKAGE] --csv FILE --headless --at SECONDS,... [--out DIR]
//! ```
//!
//! `PACKAGE` defaults to `assets/demo/avatar.travatar` (what `cargo xtask
//! demo` exports); it needs an expression model (`expression.onnx`) to
//! follow the blendshapes (`tests/data/tiny.travatar` has one). `--csv`
//! defaults to `assets/clips/synthetic.csv`; `--udp PORT` listens instead
//! (the app's default port is 11111; point the app's Live Link target at
//! this machine). `--env` defaults to `assets/env/studio.exr`. Headless (no
//! window, works on lavapipe): renders `N` frames (default 6, 640x640)
//! into `DIR/puppet_0000.png`, ... (default `target/puppet`); with a clip
//! the frames are spread evenly over its most expressive stretch (a third
//! of it, at most 4 s: `CsvClip::most_expressive`) or show the clip times
//! of `--at 0.5,1.2,...` (seconds; from the front), with UDP each shows the
//! newest packet when the frame starts (the drive is held while it decodes
//! and renders). The camera is framed on the package's template (the bust
//! fills most of the view) and turns from 20 degrees left to 20 right over
//! the frames, so that the relighting reads.

mod common;
#[path = "common/sky.rs"]
mod sky;

use bevy::light::Skybox;
use bevy::prelude::*;
use common::{Args, Orbit, run_headless};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use travatar::core::drive::{CsvClip, CsvOptions, DEFAULT_PORT};
use travatar::drive::livelink::{LiveLinkUdpState, log_clip_warnings};
use travatar::drive::video::VideoDriveState;
use travatar::headless::{CaptureSink, capture_target, headless_app};
use travatar::lighting::LightingCache;
use travatar::{
    Avatar, AvatarLighting, AvatarPackage, LightSource, LiveLinkClip, LiveLinkCsvDrive,
    LiveLinkUdpDrive, TravatarSystems, VideoDrive, VideoSource,
};

const NAME: &str = "puppet";
/// The longest stretch of a clip the headless frames show, seconds.
const STRETCH_S: f64 = 4.0;
/// The headless camera's turn either side of the front, radians.
const ORBIT_YAW: f32 = 0.35;
const USAGE: &str = " [--csv FILE | --udp PORT | --video FILE | --images DIR] [--env MAP.exr] \
     [--screenshot PNG] [--at SECONDS,...]";

/// Where the face comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// A recorded Live Link Face CSV.
    Csv(PathBuf),
    /// The app's UDP stream on this port.
    Udp(u16),
    /// The face tracker on a video file or an image folder.
    Video(VideoSource),
}

/// The face tracker on webcam `index` (the `webcam` feature).
#[cfg(feature = "webcam")]
fn webcam_source(index: u32) -> Result<Source, String> {
    Ok(Source::Video(VideoSource::Webcam(index)))
}

/// Without the `webcam` feature: says how to get it.
#[cfg(not(feature = "webcam"))]
fn webcam_source(index: u32) -> Result<Source, String> {
    Err(format!(
        "--webcam {index}: this build has no webcam support: build the example with \
         `--features webcam` (it needs libclang, Debian's libclang1-14)"
    ))
}

/// The command line: the examples' shared options and puppet's own.
pub struct PuppetArgs {
    /// Package, headless mode, frames, output.
    pub common: Args,
    /// The face source.
    pub source: Source,
    /// The environment map.
    pub env: PathBuf,
    /// Window mode: write a screenshot here once the avatar shows its
    /// decoded frame, then exit.
    pub screenshot: Option<PathBuf>,
    /// Headless with a clip: show these clip times (seconds), one frame
    /// each, from the front, instead of its most expressive stretch.
    pub at: Option<Vec<f64>>,
}

impl PuppetArgs {
    /// Parses `args` (without the program name).
    pub fn parse(args: impl IntoIterator<Item = String>) -> Result<PuppetArgs, String> {
        let mut source = Source::Csv(sky::root().join("assets/clips/synthetic.csv"));
        let mut env = sky::root().join("assets/env/studio.exr");
        let mut screenshot = None;
        let mut at = None;
        let mut rest = Vec::new();
        let mut it = args.into_iter().peekable();
        while let Some(arg) = it.next() {
            let mut value = |flag: &str| it.next().ok_or(format!("{flag} needs a value"));
            match arg.as_str() {
                "--csv" => source = Source::Csv(PathBuf::from(value("--csv")?)),
                "--udp" => {
                    let v = value("--udp")?;
                    source = Source::Udp(v.parse().map_err(|e| {
                        format!("--udp {v}: {e} (a UDP port, e.g. {DEFAULT_PORT})")
                    })?);
                }
                "--video" => {
                    source = Source::Video(VideoSource::File(PathBuf::from(value("--video")?)))
                }
                "--webcam" => {
                    let index = match it.next_if(|v| !v.starts_with("--")) {
                        Some(v) => v
                            .parse::<u32>()
                            .map_err(|e| format!("--webcam {v}: {e} (a camera index, e.g. 0)"))?,
                        None => 0,
                    };
                    source = webcam_source(index)?;
                }
                "--images" => {
                    source = Source::Video(VideoSource::Images {
                        dir: PathBuf::from(value("--images")?),
                        fps: 30.0,
                    })
                }
                "--env" => env = PathBuf::from(value("--env")?),
                "--screenshot" => screenshot = Some(PathBuf::from(value("--screenshot")?)),
                "--at" => at = Some(parse_times(&value("--at")?)?),
                _ => rest.push(arg),
            }
        }
        let mut common = Args::parse_from(NAME, rest, USAGE)?;
        if let Some(times) = &at {
            if !matches!(source, Source::Csv(_)) || !common.headless {
                return Err("--at needs a clip (--csv, the default) and --headless".into());
            }
            common.frames = times.len() as u32;
        }
        Ok(PuppetArgs {
            common,
            source,
            env,
            screenshot,
            at,
        })
    }
}

/// `--at`'s list: comma-separated clip times in seconds, each finite and
/// not negative.
fn parse_times(list: &str) -> Result<Vec<f64>, String> {
    let times = list
        .split(',')
        .map(|t| match t.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
            _ => Err(format!(
                "--at {list}: {t:?} is not a clip time in seconds (e.g. --at 0.5,1.2)"
            )),
        })
        .collect::<Result<Vec<f64>, String>>()?;
    if times.len() > 64 {
        return Err(format!("--at {list}: {} times, at most 64", times.len()));
    }
    Ok(times)
}

/// The map as a skybox, and its automatic-exposure gain for the package.
#[derive(Resource)]
struct Environment {
    file: PathBuf,
    cube: Handle<Image>,
    gain: Option<f32>,
}

fn load_environment(path: &Path, images: &mut Assets<Image>) -> Result<Environment, String> {
    Ok(Environment {
        file: path.to_path_buf(),
        cube: sky::load_cube(path, images)?,
        gain: None,
    })
}

/// The skybox shows the map with the avatar's exposure, in the radiance
/// units the marcher writes (so sky and avatar agree), as in relight.
fn sync_skybox(
    mut env: ResMut<Environment>,
    models: Res<Assets<AvatarPackage>>,
    mut cache: Local<LightingCache>,
    avatars: Query<(&Avatar, &AvatarLighting)>,
    mut cameras: Query<(&mut Skybox, &bevy::camera::Exposure)>,
) {
    let Ok((avatar, lighting)) = avatars.single() else {
        return;
    };
    if env.gain.is_none()
        && let Some(model) = models.get(&avatar.package)
    {
        env.gain = sky::map_gain(&env.file, model, &mut cache);
    }
    let display_gain = models
        .get(&avatar.package)
        .map_or(1.0, |m| m.manifest.light_scale.display_gain_or_one());
    for (mut skybox, exposure) in &mut cameras {
        sky::show(
            &mut skybox,
            &env.cube,
            exposure,
            env.gain,
            display_gain,
            lighting,
        );
    }
}

/// Spawns the avatar (driven by `source`) and the camera; the clip is read
/// here (its warnings logged) so that it can live outside the asset folder.
fn spawn_scene(
    app: &mut App,
    package_file: &str,
    source: &Source,
    target: Option<(Handle<Image>, CaptureSink)>,
) -> Result<(), String> {
    let world = app.world_mut();
    let model: Handle<AvatarPackage> = world
        .resource::<AssetServer>()
        .load(package_file.to_string());
    let mut avatar = world.spawn((
        Avatar::new(model),
        AvatarLighting::new(LightSource::CameraEnvironment),
    ));
    match source {
        Source::Csv(path) => {
            let clip = CsvClip::load(path, &CsvOptions::default()).map_err(|e| e.to_string())?;
            log_clip_warnings(path, &clip);
            let clip = avatar.world_scope(|w| {
                w.resource_mut::<Assets<LiveLinkClip>>()
                    .add(LiveLinkClip(clip))
            });
            avatar.insert(LiveLinkCsvDrive::new(clip));
        }
        Source::Udp(port) => {
            avatar.insert(LiveLinkUdpDrive::new(*port));
        }
        Source::Video(v) => {
            avatar.insert(VideoDrive::new(v.clone()));
        }
    }
    sky::spawn_camera(world, target);
    Ok(())
}

/// Headless, a stream is shown frame by frame: once a packet has been
/// applied the drive holds it until the next output frame (else a 60 Hz
/// stream would change the avatar faster than it decodes and renders).
fn hold_after_packet(mut drives: Query<(&mut LiveLinkUdpDrive, &LiveLinkUdpState)>) {
    for (mut drive, state) in &mut drives {
        if !drive.paused && state.last_frame().is_some() {
            drive.paused = true;
        }
    }
}

/// Renders `args.common.frames` frames headless into `args.common.out`.
pub fn run_puppet_headless(args: &PuppetArgs) -> Result<(), String> {
    let (dir, file) = args.common.asset_location()?;
    let mut app = headless_app(Some(&dir));
    let (w, h) = args.common.size;
    let mut images = app.world_mut().resource_mut::<Assets<Image>>();
    let image = capture_target(&mut images, w, h);
    let env = load_environment(&args.env, &mut images)?;
    app.insert_resource(env)
        .add_systems(Update, (sky::frame_on_package, sync_skybox).chain())
        .add_systems(PostUpdate, hold_after_packet.after(TravatarSystems::Drive));
    let sink = CaptureSink::default();
    spawn_scene(&mut app, &file, &args.source, Some((image, sink.clone())))?;
    let frames = args.common.frames.max(1);
    // A clip shows its most expressive stretch (a third of it, at most
    // STRETCH_S), the camera turning slowly about the head so that the
    // relighting reads.
    let is_clip = matches!(args.source, Source::Csv(_));
    run_headless(app, &args.common, sink, NAME, |world, k| {
        let turn = if frames > 1 && args.at.is_none() {
            k as f32 / (frames - 1) as f32 * 2.0 - 1.0
        } else {
            0.0
        };
        for (mut orbit, mut transform) in world
            .query::<(&mut Orbit, &mut Transform)>()
            .iter_mut(world)
        {
            orbit.yaw = ORBIT_YAW * turn;
            *transform = orbit.transform();
        }
        // From the clip asset spawn_scene added (one pass over its rows).
        let stretch = is_clip.then(|| {
            let handle = world
                .query::<&LiveLinkCsvDrive>()
                .iter(world)
                .next()
                .map(|d| d.clip.clone())?;
            let clip = &world.resource::<Assets<LiveLinkClip>>().get(&handle)?.0;
            Some(clip.most_expressive((clip.duration() / 3.0).min(STRETCH_S)))
        });
        match stretch.flatten() {
            Some((a, b)) => {
                // A clip is posed by hand: frame k shows clip time
                // a + (b - a) k / N, or the k-th of `--at`.
                let t = match &args.at {
                    Some(times) => times[k as usize],
                    None => a + (b - a) * k as f64 / frames as f64,
                };
                for mut d in world.query::<&mut LiveLinkCsvDrive>().iter_mut(world) {
                    d.playing = false;
                    d.position = t;
                }
                format!(
                    "clip time {t:.2} s, yaw {:.0} degrees",
                    (ORBIT_YAW * turn).to_degrees()
                )
            }
            None => {
                // The next update applies the newest packet, then holds it.
                for mut d in world.query::<&mut LiveLinkUdpDrive>().iter_mut(world) {
                    d.paused = false;
                }
                let mut states = world.query::<&LiveLinkUdpState>();
                let mut tracked = world.query::<&VideoDriveState>();
                match (states.iter(world).next(), tracked.iter(world).next()) {
                    (Some(s), _) => {
                        let (ok, bad) = s.counts();
                        format!("{ok} packets, {bad} malformed")
                    }
                    (None, Some(v)) => {
                        let (frames, faces) = v.counts();
                        match (v.error(), v.lost) {
                            (Some(e), _) => format!("video drive: {e}"),
                            (None, Some(why)) => {
                                format!("{frames} frames tracked, {faces} faces; now: {why}")
                            }
                            (None, None) => format!("{frames} frames tracked, {faces} faces"),
                        }
                    }
                    (None, None) => "no source yet".into(),
                }
            }
        }
    })
}

fn main() -> ExitCode {
    let result = PuppetArgs::parse(std::env::args().skip(1)).and_then(|args| {
        if args.common.headless {
            run_puppet_headless(&args)
        } else {
            run_window(&args)
        }
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{NAME}: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(feature = "window")]
fn run_window(args: &PuppetArgs) -> Result<(), String> {
    let (dir, file) = args.common.asset_location()?;
    let mut app = App::new();
    app.insert_resource(args.common.decode);
    app.add_plugins(DefaultPlugins.set(AssetPlugin {
        file_path: dir.to_string_lossy().into_owned(),
        ..default()
    }))
    .add_plugins(travatar::TravatarPlugin);
    let env = load_environment(
        &args.env,
        &mut app.world_mut().resource_mut::<Assets<Image>>(),
    )?;
    app.insert_resource(env).add_systems(
        Update,
        (
            sky::frame_on_package,
            common::orbit_keys,
            sync_skybox,
            orbit_camera,
        )
            .chain(),
    );
    spawn_scene(&mut app, &file, &args.source, None)?;
    if let Some(path) = &args.screenshot {
        app.insert_resource(ScreenshotTo {
            path: path.clone(),
            shown_for: 0,
            asked: false,
            black: 0,
        })
        .add_systems(Last, screenshot_when_decoded);
    }
    match app.run() {
        AppExit::Success => Ok(()),
        AppExit::Error(code) => Err(format!("the app exited with code {code}")),
    }
}

/// `--screenshot`: where to write the window's picture.
#[cfg(feature = "window")]
#[derive(Resource)]
struct ScreenshotTo {
    path: PathBuf,
    /// Frames the window has shown a decoded avatar for.
    shown_for: u32,
    asked: bool,
    /// Screenshots that came back entirely black and were taken again.
    black: u32,
}

/// Frames a decoded avatar is shown before the screenshot: the window's
/// first presented frames can still be black (seen under Xvfb).
#[cfg(feature = "window")]
const SCREENSHOT_AFTER_FRAMES: u32 = 10;

/// Entirely black screenshots taken again before one is written as it is:
/// on a slow machine under Xvfb the window had still presented nothing
/// [`SCREENSHOT_AFTER_FRAMES`] frames after the first decoded one (a sky is
/// never all zeros, so a black picture is one the window has not shown yet).
#[cfg(feature = "window")]
const BLACK_SCREENSHOT_RETRIES: u32 = 20;

/// Once the avatar has shown decoded frames for
/// [`SCREENSHOT_AFTER_FRAMES`] frames (the clip plays on, so its inputs
/// keep changing), asks for a screenshot of the window; its observer
/// writes it and exits the app, or, while the picture is entirely black,
/// asks again after as many frames (at most [`BLACK_SCREENSHOT_RETRIES`]
/// times).
#[cfg(feature = "window")]
fn screenshot_when_decoded(
    mut commands: Commands,
    mut to: ResMut<ScreenshotTo>,
    avatars: Query<&travatar::DecodeState>,
) {
    use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
    if to.asked || !avatars.iter().any(|s| s.decodes() > 0) {
        return;
    }
    to.shown_for += 1;
    if to.shown_for < SCREENSHOT_AFTER_FRAMES {
        return;
    }
    to.asked = true;
    let path = to.path.clone();
    commands.spawn(Screenshot::primary_window()).observe(
        move |shot: On<ScreenshotCaptured>,
              mut exit: MessageWriter<AppExit>,
              mut to: ResMut<ScreenshotTo>| {
            let picture = shot
                .image
                .clone()
                .try_into_dynamic()
                .map(|img| img.to_rgb8())
                .map_err(|e| e.to_string());
            let all_black = picture
                .as_ref()
                .is_ok_and(|rgb| rgb.as_raw().iter().all(|&c| c == 0));
            if all_black && to.black < BLACK_SCREENSHOT_RETRIES {
                to.black += 1;
                eprintln!("{NAME}: the screenshot came back black (the window has shown nothing yet); taking it again");
                to.shown_for = 0;
                to.asked = false;
                return;
            }
            let written = picture.and_then(|rgb| {
                let tmp = path.with_extension("png.tmp");
                rgb.save_with_format(
                    &tmp,
                    bevy::image::ImageFormat::Png
                        .as_image_crate_format()
                        .expect("png"),
                )
                .map_err(|e| e.to_string())?;
                std::fs::rename(&tmp, &path).map_err(|e| e.to_string())
            });
            match written {
                Ok(()) => {
                    println!("screenshot {}", path.display());
                    exit.write(AppExit::Success);
                }
                Err(e) => {
                    eprintln!(
                        "{NAME}: cannot write the screenshot {}: {e}",
                        path.display()
                    );
                    exit.write(AppExit::error());
                }
            }
        },
    );
}

/// The camera follows its orbit (arrow keys, `W`/`S`).
#[cfg(feature = "window")]
fn orbit_camera(mut cameras: Query<(&Orbit, &mut Transform)>) {
    for (orbit, mut transform) in &mut cameras {
        *transform = orbit.transform();
    }
}

#[cfg(not(feature = "window"))]
fn run_window(_args: &PuppetArgs) -> Result<(), String> {
    Err(
        "this build has no window: run with `--headless`, or build with `--features window` \
         (winit, X11)"
            .into(),
    )
}
