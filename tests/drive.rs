//! Drive sources: a Live Link Face CSV clip plays with Bevy's `Time` and
//! loops; the UDP source takes packets over loopback (newest wins,
//! malformed ones skipped); blendshape drives run through the fixture's
//! `expression.onnx`; the puppet example renders headless.
//!
//! The expression model and the example's decodes need ONNX Runtime
//! (`ORT_DYLIB_PATH`): without it those tests print a note and pass, unless
//! `TRAVATAR_REQUIRE_ORT=1`.

mod common;

#[allow(dead_code, reason = "the example's `main` is not called here")]
#[path = "../examples/puppet.rs"]
mod puppet;

use bevy::app::PluginGroup;
use bevy::asset::AssetPlugin;
use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use travatar::core::drive::{BlendshapeFrame, CsvClip, LiveLinkPacket, arkit};
use travatar::core::package::Package;
use travatar::drive::livelink::{LiveLinkUdpState, head_rotation, weights_in_order};
use travatar::drive::resolve;
use travatar::error::report;
use travatar::runtime::LightInput;
use travatar::{
    Avatar, AvatarAssetPlugin, AvatarDrive, AvatarDrivePlugin, AvatarLightingPlugin, AvatarPackage,
    AvatarPrimitives, BankEntry, DecodeState, ExpressionInput, LiveLinkClip, LiveLinkCsvDrive,
    LiveLinkDrivePlugin, LiveLinkFrame, LiveLinkUdpDrive, ResolvedLight, TravatarPlugin,
    TravatarRenderPlugin,
};

const FIXTURE: &str = "tests/data/tiny.travatar";

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// An app with the drive plugins (Live Link, video) and no renderer; `Time` advances by
/// `step` each update.
fn drive_app(step: Duration) -> App {
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin::default(),
        AvatarAssetPlugin::default(),
        AvatarDrivePlugin,
        LiveLinkDrivePlugin,
        travatar::VideoDrivePlugin,
    ))
    .insert_resource(TimeUpdateStrategy::ManualDuration(step));
    common::finish_plugins(&mut app);
    app
}

const JAW: usize = 17;

/// `n` rows at 10 fps: row `i` has `JawOpen = i / 10` and head yaw `i / 100`.
fn ramp_clip(n: usize) -> CsvClip {
    assert_eq!(arkit::index("jawOpen"), Some(JAW));
    let frames = (0..n)
        .map(|i| {
            let mut f = BlendshapeFrame {
                time: i as f64 / 10.0,
                head: Some([i as f32 / 100.0, 0.0, 0.0]),
                ..BlendshapeFrame::default()
            };
            f.weights[JAW] = i as f32 / 10.0;
            f
        })
        .collect();
    CsvClip::from_frames(frames, 10.0).unwrap()
}

fn drive_weights(app: &App, e: Entity) -> Vec<f32> {
    match &app.world().get::<Avatar>(e).unwrap().drive {
        AvatarDrive::Blendshapes(w) => w.clone(),
        other => panic!("expected a blendshape drive, got {other:?}"),
    }
}

#[test]
fn csv_drive_advances_with_time_and_loops() {
    let mut app = drive_app(Duration::from_millis(100));
    let clip = app
        .world_mut()
        .resource_mut::<Assets<LiveLinkClip>>()
        .add(LiveLinkClip(ramp_clip(5)));
    let e = app
        .world_mut()
        .spawn((Avatar::new(Handle::default()), LiveLinkCsvDrive::new(clip)))
        .id();
    // Duration 0.5 s (5 rows at 10 fps): positions step by 0.1 s and wrap.
    let mut positions = Vec::new();
    for _ in 0..8 {
        app.update();
        let drive = app.world().get::<LiveLinkCsvDrive>(e).unwrap().clone();
        let frame = app.world().get::<LiveLinkFrame>(e).unwrap().0;
        assert!((0.0..0.5).contains(&drive.position), "{}", drive.position);
        assert!((frame.time - drive.position).abs() < 1e-9);
        // No model: the weights are in ARKit order; rows are sampled at
        // their own times, so JawOpen is the position (the wrap blends the
        // last row back to the first).
        let w = drive_weights(&app, e);
        assert_eq!(w.len(), arkit::COUNT);
        if drive.position <= 0.4 + 1e-6 {
            assert!((w[JAW] as f64 - drive.position).abs() < 1e-4, "{w:?}");
        }
        let rot = app.world().get::<Avatar>(e).unwrap().head_pose.rotation;
        let yaw = frame.head.unwrap()[0];
        assert!(rot.abs_diff_eq(head_rotation([yaw, 0.0, 0.0]), 1e-6));
        positions.push(drive.position);
    }
    let steps: Vec<f64> = positions
        .windows(2)
        .map(|p| (p[1] - p[0]).rem_euclid(0.5))
        .collect();
    for s in &steps {
        assert!((s - 0.1).abs() < 1e-6, "steps {steps:?} of {positions:?}");
    }
    assert!(
        positions.windows(2).any(|p| p[1] < p[0]),
        "never looped: {positions:?}"
    );

    // Paused: the position stays; not looping: it holds at the end.
    app.world_mut()
        .get_mut::<LiveLinkCsvDrive>(e)
        .unwrap()
        .playing = false;
    let before = app.world().get::<LiveLinkCsvDrive>(e).unwrap().position;
    app.update();
    assert_eq!(
        app.world().get::<LiveLinkCsvDrive>(e).unwrap().position,
        before
    );
    {
        let mut d = app.world_mut().get_mut::<LiveLinkCsvDrive>(e).unwrap();
        d.playing = true;
        d.looping = false;
        d.speed = 4.0;
    }
    for _ in 0..3 {
        app.update();
    }
    let d = app.world().get::<LiveLinkCsvDrive>(e).unwrap();
    assert!((d.position - 0.5).abs() < 1e-9, "{}", d.position);
    assert!((drive_weights(&app, e)[JAW] - 0.4).abs() < 1e-6);
}

#[test]
fn csv_clip_loads_as_an_asset() {
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin {
            file_path: root().join("assets").to_string_lossy().into_owned(),
            ..default()
        },
        AvatarAssetPlugin::default(),
        AvatarDrivePlugin,
        LiveLinkDrivePlugin,
    ));
    common::finish_plugins(&mut app);
    let clip: Handle<LiveLinkClip> = app
        .world()
        .resource::<AssetServer>()
        .load("clips/synthetic.csv");
    let t0 = Instant::now();
    while app
        .world()
        .resource::<Assets<LiveLinkClip>>()
        .get(&clip)
        .is_none()
    {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the clip did not load"
        );
        app.update();
    }
    let loaded = app
        .world()
        .resource::<Assets<LiveLinkClip>>()
        .get(&clip)
        .unwrap();
    assert!(loaded.0.duration() > 1.0);
    assert!(
        loaded
            .0
            .frames()
            .iter()
            .any(|f| f.weights.iter().any(|&w| w > 0.0))
    );
}

fn send(socket: &UdpSocket, port: u16, bytes: &[u8]) {
    socket.send_to(bytes, ("127.0.0.1", port)).unwrap();
}

fn packet(jaw: f32, yaw: f32) -> Vec<u8> {
    let mut f = BlendshapeFrame {
        head: Some([yaw, 0.0, 0.0]),
        ..BlendshapeFrame::default()
    };
    f.weights[JAW] = jaw;
    LiveLinkPacket::from_frame(&f, "test", "00000000-0000-0000-0000-000000000000", (60, 1))
        .encode()
        .unwrap()
}

/// Updates until `done` holds (a guard against hangs, not a frame count).
fn update_until(app: &mut App, what: &str, done: impl Fn(&mut App) -> bool) {
    let t0 = Instant::now();
    loop {
        app.update();
        if done(app) {
            return;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "timed out: {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn udp_drive_takes_the_newest_packet_and_skips_malformed_ones() {
    let mut app = drive_app(Duration::from_millis(16));
    let e = app
        .world_mut()
        .spawn((Avatar::new(Handle::default()), LiveLinkUdpDrive::new(0)))
        .id();
    update_until(&mut app, "the socket", |app| {
        app.world().get::<LiveLinkUdpState>(e).is_some()
    });
    let port = app
        .world()
        .get::<LiveLinkUdpState>(e)
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    // Nothing received yet: the drive is untouched.
    app.update();
    assert_eq!(
        app.world().get::<Avatar>(e).unwrap().drive,
        AvatarDrive::Neutral
    );

    let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
    let good = packet(0.25, 0.2);
    send(&sender, port, b"not a live link packet");
    send(&sender, port, &good[..good.len() - 1]); // truncated
    let mut trailing = good.clone();
    trailing.push(0);
    send(&sender, port, &trailing);
    send(&sender, port, &good);
    let counts = |app: &mut App| app.world().get::<LiveLinkUdpState>(e).unwrap().counts();
    update_until(&mut app, "one good and three malformed packets", |app| {
        counts(app) == (1, 3) && app.world().get::<LiveLinkFrame>(e).is_some()
    });
    app.update();
    let w = drive_weights(&app, e);
    assert_eq!(w.len(), arkit::COUNT);
    assert!((w[JAW] - 0.25).abs() < 1e-6);
    let rot = app.world().get::<Avatar>(e).unwrap().head_pose.rotation;
    assert!(rot.abs_diff_eq(head_rotation([0.2, 0.0, 0.0]), 1e-6));

    // Two packets between frames: the newer one wins.
    send(&sender, port, &packet(0.5, 0.0));
    send(&sender, port, &packet(0.75, 0.0));
    let t0 = Instant::now();
    while counts(&mut app).0 < 3 {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "packets not received"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    app.update();
    app.update();
    assert!((drive_weights(&app, e)[JAW] - 0.75).abs() < 1e-6);
    assert_eq!(counts(&mut app), (3, 3));

    // Paused: packets are received but the drive holds until resumed.
    app.world_mut()
        .get_mut::<LiveLinkUdpDrive>(e)
        .unwrap()
        .paused = true;
    send(&sender, port, &packet(0.125, 0.0));
    let t0 = Instant::now();
    while counts(&mut app).0 < 4 {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "packet not received"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    app.update();
    assert!((drive_weights(&app, e)[JAW] - 0.75).abs() < 1e-6);
    app.world_mut()
        .get_mut::<LiveLinkUdpDrive>(e)
        .unwrap()
        .paused = false;
    app.update();
    assert!((drive_weights(&app, e)[JAW] - 0.125).abs() < 1e-6);
}

fn fixture_model() -> AvatarPackage {
    let package = Package::read(&root().join(FIXTURE)).unwrap();
    AvatarPackage::from_package(package, "tiny.travatar", 1).unwrap()
}

#[test]
fn blendshapes_resolve_through_the_expression_model() {
    if !common::have_runtime("blendshapes_resolve_through_the_expression_model") {
        return;
    }
    let model = fixture_model();
    let z_dim = model.manifest.config.z_dim;
    let names = &model.manifest.expression.as_ref().unwrap().blendshapes;
    assert_eq!(names.len(), arkit::COUNT);

    let mut a = BlendshapeFrame::default();
    a.set_weight("jawOpen", 0.8);
    let mut b = BlendshapeFrame::default();
    b.set_weight("MOUTHSMILELEFT", 0.9);
    b.set_weight("eyeBlinkRight", 1.0);
    let za = resolve(
        &AvatarDrive::Blendshapes(weights_in_order(&a, names)),
        &model,
    )
    .unwrap();
    let zb = resolve(
        &AvatarDrive::Blendshapes(weights_in_order(&b, names)),
        &model,
    )
    .unwrap();
    for z in [&za, &zb] {
        assert_eq!(z.len(), z_dim);
        assert!(z.iter().all(|v| v.is_finite()));
    }
    let d: f32 = za.iter().zip(&zb).map(|(x, y)| (x - y).abs()).sum();
    assert!(d > 1e-4, "different weights gave the same code");

    // Channels the source lacks are zero in the package's order; a wrong
    // count or non-finite weights are errors.
    let mut only_jaw = vec![0.0; arkit::COUNT];
    only_jaw[JAW] = 0.8;
    assert_eq!(weights_in_order(&a, names), only_jaw);
    let err = report(&resolve(&AvatarDrive::Blendshapes(vec![0.0; 53]), &model).unwrap_err());
    assert!(err.contains("53") && err.contains("52"), "{err}");
    let mut nan = vec![0.0; 52];
    nan[3] = f32::NAN;
    let err = report(&resolve(&AvatarDrive::Blendshapes(nan), &model).unwrap_err());
    assert!(err.contains("not finite"), "{err}");
}

#[test]
fn a_package_without_an_expression_model_says_so() {
    let mut package = Package::read(&root().join(FIXTURE)).unwrap();
    package.manifest.expression = None;
    package.expression = None;
    let model = AvatarPackage::from_package(package, "tiny.travatar", 1).unwrap();
    assert!(model.expression.is_none());
    let err = report(&resolve(&AvatarDrive::Blendshapes(vec![0.5; 52]), &model).unwrap_err());
    assert!(err.contains("no expression model"), "{err}");
    // Other drives still resolve.
    assert_eq!(
        resolve(&AvatarDrive::Neutral, &model).unwrap().len(),
        model.manifest.config.z_dim
    );
}

#[test]
fn puppet_renders_headless_with_the_clip() {
    let _serial = common::SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out: PathBuf = std::env::temp_dir().join(format!("travatar-puppet-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let args = puppet::PuppetArgs::parse(
        [
            root().join(FIXTURE).to_string_lossy().as_ref(),
            "--headless",
            "--frames",
            "3",
            "--size",
            "48x48",
            "--out",
            out.to_string_lossy().as_ref(),
        ]
        .map(String::from),
    )
    .unwrap();
    assert!(matches!(args.source, puppet::Source::Csv(_)));
    puppet::run_puppet_headless(&args).unwrap();
    for k in 0..3 {
        let png = out.join(format!("puppet_{k:04}.png"));
        assert!(png.is_file(), "{} missing", png.display());
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn puppet_shows_the_clip_times_it_is_given() {
    let parse = |extra: &[&str]| {
        let mut args = vec![root().join(FIXTURE).to_string_lossy().into_owned()];
        args.extend(extra.iter().map(|s| s.to_string()));
        puppet::PuppetArgs::parse(args)
    };
    let args = parse(&["--headless", "--at", "0.1, 0.5,2", "--frames", "9"]).unwrap();
    assert_eq!(args.at, Some(vec![0.1, 0.5, 2.0]));
    assert_eq!(args.common.frames, 3, "one frame per clip time");
    for (bad, says) in [
        (
            vec!["--headless", "--at", "0.1,soon"],
            "\"soon\" is not a clip time",
        ),
        (vec!["--headless", "--at", "-1"], "is not a clip time"),
        (
            vec!["--at", "0.1"],
            "needs a clip (--csv, the default) and --headless",
        ),
        (
            vec!["--headless", "--images", "frames", "--at", "0.1"],
            "needs a clip",
        ),
    ] {
        let e = parse(&bad)
            .err()
            .unwrap_or_else(|| panic!("{bad:?} was taken"));
        assert!(e.contains(says), "{bad:?}: {e}");
    }

    let _serial = common::SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out: PathBuf =
        std::env::temp_dir().join(format!("travatar-puppet-at-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let args = parse(&[
        "--headless",
        "--at",
        "0.2,1.0",
        "--size",
        "48x48",
        "--out",
        out.to_string_lossy().as_ref(),
    ])
    .unwrap();
    puppet::run_puppet_headless(&args).unwrap();
    for k in 0..2 {
        let png = out.join(format!("puppet_{k:04}.png"));
        assert!(png.is_file(), "{} missing", png.display());
    }
    assert!(!out.join("puppet_0002.png").exists());
    let _ = std::fs::remove_dir_all(&out);
}

/// Spawns an avatar of `model` played by a ramp clip in `app`.
fn spawn_clip_avatar(app: &mut App, model: AvatarPackage) -> Entity {
    let world = app.world_mut();
    let model = world.resource_mut::<Assets<AvatarPackage>>().add(model);
    let clip = world
        .resource_mut::<Assets<LiveLinkClip>>()
        .add(LiveLinkClip(ramp_clip(5)));
    world
        .spawn((Avatar::new(model), LiveLinkCsvDrive::new(clip)))
        .id()
}

#[test]
fn a_played_clip_gives_codes_or_one_error() {
    // Without an expression model: one error, kept while the clip plays.
    let mut app = drive_app(Duration::from_millis(100));
    let mut package = Package::read(&root().join(FIXTURE)).unwrap();
    package.manifest.expression = None;
    package.expression = None;
    let e = spawn_clip_avatar(
        &mut app,
        AvatarPackage::from_package(package, "tiny.travatar", 1).unwrap(),
    );
    app.update();
    app.update();
    let first = app
        .world()
        .entity(e)
        .get_ref::<ExpressionInput>()
        .unwrap()
        .last_changed();
    for _ in 0..3 {
        app.update();
        let input = app.world().entity(e).get_ref::<ExpressionInput>().unwrap();
        let err = report(input.0.as_ref().unwrap_err());
        assert!(err.contains("no expression model"), "{err}");
        assert_eq!(
            input.last_changed(),
            first,
            "the error was set (and logged) again"
        );
    }

    // With one: a code of z_dim per frame, changing as the clip plays.
    if !common::have_runtime("a_played_clip_gives_codes_or_one_error") {
        return;
    }
    let mut app = drive_app(Duration::from_millis(100));
    let model = fixture_model();
    let z_dim = model.manifest.config.z_dim;
    let e = spawn_clip_avatar(&mut app, model);
    let mut codes = Vec::new();
    for _ in 0..3 {
        app.update();
        let input = app.world().get::<ExpressionInput>(e).unwrap();
        let z = input.0.clone().unwrap();
        assert_eq!(z.len(), z_dim);
        codes.push(z);
    }
    assert!(
        codes.windows(2).all(|c| c[0] != c[1]),
        "the code did not follow the clip"
    );
}

#[test]
fn drives_resolve_to_codes_or_say_what_is_wrong() {
    let m = fixture_model();
    let z_dim = m.manifest.config.z_dim;
    let bank = &m.manifest.expression_bank;
    assert_eq!(
        resolve(&AvatarDrive::Neutral, &m).unwrap(),
        vec![0.0; z_dim]
    );
    let code: Vec<f32> = (0..z_dim).map(|i| i as f32 * 0.1).collect();
    assert_eq!(
        resolve(&AvatarDrive::ExpressionCode(code.clone()), &m).unwrap(),
        code
    );
    let last = bank.len() - 1;
    assert_eq!(
        resolve(&AvatarDrive::Bank(BankEntry::Index(last)), &m).unwrap(),
        bank[last].z
    );
    assert_eq!(
        resolve(
            &AvatarDrive::Bank(BankEntry::Name(bank[1].name.clone())),
            &m
        )
        .unwrap(),
        bank[1].z
    );
    let e = report(&resolve(&AvatarDrive::ExpressionCode(vec![0.0; 3]), &m).unwrap_err());
    assert!(e.contains('3') && e.contains(&z_dim.to_string()), "{e}");
    let e = report(&resolve(&AvatarDrive::ExpressionCode(vec![f32::NAN; z_dim]), &m).unwrap_err());
    assert!(e.contains("not finite"), "{e}");
    let e = report(&resolve(&AvatarDrive::Bank(BankEntry::Index(bank.len())), &m).unwrap_err());
    assert!(e.contains(&bank.len().to_string()), "{e}");
    let e = report(&resolve(&AvatarDrive::Bank(BankEntry::Name("nope".into())), &m).unwrap_err());
    assert!(e.contains("\"nope\"") && e.contains(&bank[0].name), "{e}");
    let n = m.manifest.expression.as_ref().unwrap().blendshapes.len();
    match &m.expression {
        Some(Ok(_)) => {
            let z0 = resolve(&AvatarDrive::Blendshapes(vec![0.0; n]), &m).unwrap();
            let mut w = vec![0.0; n];
            w[0] = 1.0;
            let z1 = resolve(&AvatarDrive::Blendshapes(w), &m).unwrap();
            assert_eq!(z0.len(), z_dim);
            assert!(z0.iter().chain(&z1).all(|v| v.is_finite()));
            assert_ne!(z0, z1, "the weights change nothing");
            let e = report(&resolve(&AvatarDrive::Blendshapes(vec![0.0; 4]), &m).unwrap_err());
            assert!(e.contains('4') && e.contains(&n.to_string()), "{e}");
        }
        other => {
            if std::env::var("TRAVATAR_REQUIRE_ORT").is_ok_and(|v| v == "1") {
                panic!("ONNX Runtime is required (TRAVATAR_REQUIRE_ORT=1): {other:?}");
            }
            let e = report(&resolve(&AvatarDrive::Blendshapes(vec![0.0; n]), &m).unwrap_err());
            assert!(e.contains("blendshape drive"), "{e}");
        }
    }
}

/// A code for the fixture, neither neutral nor a bank entry.
fn some_code(z_dim: usize) -> Vec<f32> {
    (0..z_dim).map(|i| (i as f32 * 0.37).sin()).collect()
}

/// Sets every avatar's drive to `.0` once, in `Update`.
#[derive(Resource)]
struct NextDrive(Option<AvatarDrive>);

fn set_drive(mut next: ResMut<NextDrive>, mut avatars: Query<&mut Avatar>) {
    if let Some(drive) = next.0.take() {
        for mut a in &mut avatars {
            a.drive = drive.clone();
        }
    }
}

#[test]
fn without_the_lighting_plugin_an_explicit_light_decodes_and_a_drive_decodes_the_same_frame() {
    if !common::have_runtime("without_the_lighting_plugin") {
        return;
    }
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin::default(),
        TravatarPlugin
            .build()
            .disable::<AvatarLightingPlugin>()
            .disable::<TravatarRenderPlugin>(),
    ))
    .insert_resource(NextDrive(None))
    .add_systems(Update, set_drive);
    common::finish_plugins(&mut app);
    let model = fixture_model();
    let (n, z_dim) = (model.n_lights(), model.manifest.config.z_dim);
    let world = app.world_mut();
    let handle = world.resource_mut::<Assets<AvatarPackage>>().add(model);
    let light = ResolvedLight(Ok(LightInput::Grey(vec![0.5; n])));
    let e = world.spawn((Avatar::new(handle), light)).id();
    let t0 = std::time::Instant::now();
    while app.world().get::<AvatarPrimitives>(e).is_none() {
        let state = app.world().get::<DecodeState>(e).unwrap();
        assert!(state.error().is_none(), "{:?}", state.error());
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no decode without the lighting plugin"
        );
        app.update();
        std::thread::sleep(Duration::from_millis(2));
    }
    let state = app.world().get::<DecodeState>(e).unwrap();
    assert_eq!(state.requested_code(), Some(&vec![0.0; z_dim][..]));

    // A drive changed in `Update` is resolved and its decode started in
    // the same frame.
    let code = some_code(z_dim);
    app.world_mut().resource_mut::<NextDrive>().0 = Some(AvatarDrive::ExpressionCode(code.clone()));
    app.update();
    let world = app.world();
    assert_eq!(world.get::<ExpressionInput>(e).unwrap().0, Ok(code.clone()));
    assert_eq!(
        world.get::<DecodeState>(e).unwrap().requested_code(),
        Some(&code[..]),
        "the drive set in Update was not decoded in the same frame"
    );
}

#[test]
fn a_video_drive_follows_the_tracked_face_then_eases_a_lost_one_to_neutral() {
    if !common::have_runtime("a_video_drive_follows_the_tracked_face") {
        return;
    }
    use travatar::drive::video::{VideoDrive, VideoDriveState, VideoSource};
    let dir = std::env::temp_dir().join(format!("travatar-video-drive-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let face = root().join("tests/data/face");
    // The face turned 25 degrees, then a dark frame: the face is lost.
    std::fs::copy(face.join("astronaut_turned.png"), dir.join("0.png")).unwrap();
    std::fs::copy(face.join("black.png"), dir.join("1.png")).unwrap();
    let mut app = drive_app(Duration::from_millis(100));
    // 2 frames a second: the loop below sees each result (the newest wins).
    let mut drive = VideoDrive::new(VideoSource::Images {
        dir: dir.clone(),
        fps: 2.0,
    });
    drive.looping = false;
    drive.options.smoothing = None;
    let e = app
        .world_mut()
        .spawn((Avatar::new(Handle::default()), drive))
        .id();
    let t0 = Instant::now();
    let mut turned = None;
    loop {
        app.update();
        let state = app.world().get::<VideoDriveState>(e);
        if let Some(err) = state.and_then(VideoDriveState::error) {
            panic!("{err}");
        }
        if turned.is_none() {
            turned = app
                .world()
                .get::<LiveLinkFrame>(e)
                .and_then(|f| f.0.head)
                .map(|h| h[2]);
        }
        if state.is_some_and(|s| s.counts() == (2, 1) && s.lost.is_some()) {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the drive never tracked both frames"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let roll = turned.expect("the tracked frame was applied");
    assert!(roll.to_degrees().abs() > 15.0, "roll {roll}");
    // Held for 0.5 s, then eased to neutral over 1 s (100 ms an update).
    let head = |app: &App| app.world().get::<LiveLinkFrame>(e).unwrap().0.head.unwrap()[2];
    app.update();
    assert!((head(&app) - roll).abs() < 1e-6, "held");
    for _ in 0..20 {
        app.update();
    }
    assert_eq!(head(&app), 0.0, "eased to neutral");
    let _ = std::fs::remove_dir_all(&dir);
}
