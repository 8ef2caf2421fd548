//! Live Link Face sources for an avatar's drive ([`LiveLinkDrivePlugin`]):
//!
//! - [`LiveLinkCsvDrive`]: a recorded Live Link Face CSV ([`LiveLinkClip`],
//!   an asset loaded from `.csv` files, or made from a
//!   [`CsvClip`] read anywhere), played by Bevy's `Time` at a speed,
//!   looping or not.
//! - [`LiveLinkUdpDrive`]: the app's live stream, UDP packets on a port
//!   (core's [`LiveLinkReceiver`], a background thread keeping the newest
//!   packet: each frame reads the newest one without blocking).
//!
//! Put one of them on an [`Avatar`] entity. Every frame (in
//! [`TravatarSystems::Drive`], before [`crate::drive::resolve_drive`]) the
//! source's frame becomes the
//! avatar's [`AvatarDrive::Blendshapes`], the 52 ARKit weights mapped by
//! name (ASCII case-insensitively) to the package's
//! `expression.blendshapes` order ([`package_weights`]; a name that is not
//! ARKit's gets 0), and, where the source has head rotations and the
//! source's `head` is on, the rotation of [`Avatar::head_pose`]
//! ([`head_rotation`]). The frame itself is kept in [`LiveLinkFrame`].
//! The avatar is written only when something changed.
//!
//! Malformed input never stops the app: a clip's malformed lines are
//! skipped when it is read (a warning per line, the first
//! [`MAX_LOGGED_WARNINGS`] of them logged), and malformed packets are
//! skipped with a warning at most every [`WARNING_INTERVAL`] saying how
//! many there were.

use crate::asset::AvatarPackage;
use crate::avatar::{Avatar, AvatarDrive, TravatarSystems, configure_sets};
use crate::error::report;
use bevy::asset::io::Reader;
use bevy::asset::{AssetLoader, LoadContext};
use bevy::prelude::*;
use std::net::SocketAddr;
use std::path::Path;
use std::time::{Duration, Instant};
use travatar_core::drive::{BlendshapeFrame, CsvClip, CsvOptions, LiveLinkReceiver};

/// At most this many of a clip's warnings are logged (the rest are counted).
pub const MAX_LOGGED_WARNINGS: usize = 10;

/// Malformed packets are reported at most this often.
pub const WARNING_INTERVAL: Duration = Duration::from_secs(2);

/// The head rotation of Live Link Face's `[HeadYaw, HeadPitch, HeadRoll]`
/// (radians) as a Bevy rotation of the head: yaw about +y (up), pitch about
/// +x (the head's left, for a head facing +z), roll about +z (the facing
/// direction), composed `R = Ry(yaw) Rx(pitch) Rz(roll)` (Bevy's
/// `EulerRot::YXZ`).
///
/// The avatar's head faces +z with y up in its own frame (the core world,
/// [`crate::coords`]), as ARKit's face anchor does (x to the face's left,
/// y up, z out of the face), so the angles apply without an axis change.
/// This is the convention of core's
/// [`travatar_core::drive::livelink_csv::head_angles`], which wrote the
/// synthetic clips; whether each sign matches the iPhone app's is not
/// verified here (flip an angle before the call if a recording turns the
/// wrong way).
pub fn head_rotation(angles: [f32; 3]) -> Quat {
    let [yaw, pitch, roll] = angles.map(|a| if a.is_finite() { a } else { 0.0 });
    Quat::from_euler(EulerRot::YXZ, yaw, pitch, roll)
}

/// The ARKit weights of `frame` in the order of `names` (matched ASCII
/// case-insensitively; a name that is not one of ARKit's 52 gets 0).
pub fn weights_in_order(frame: &BlendshapeFrame, names: &[String]) -> Vec<f32> {
    names
        .iter()
        .map(|n| frame.weight(n).unwrap_or(0.0))
        .collect()
}

/// The weights of `frame` in the order `model`'s expression model takes
/// them ([`weights_in_order`] of its `expression.blendshapes`); ARKit's
/// order ([`travatar_core::drive::arkit::NAMES`]) when there is no model yet or it has no
/// expression model.
pub fn package_weights(frame: &BlendshapeFrame, model: Option<&AvatarPackage>) -> Vec<f32> {
    match model.and_then(|m| m.manifest.expression.as_ref()) {
        Some(e) => weights_in_order(frame, &e.blendshapes),
        None => frame.weights.to_vec(),
    }
}

/// The frame a Live Link source last applied to this avatar.
#[derive(Component, Clone, Copy, Debug, PartialEq)]
pub struct LiveLinkFrame(pub BlendshapeFrame);

/// Writes `frame` into the avatar (drive, and the head rotation when `head`
/// and the frame has one), touching it only when something differs.
pub(crate) fn apply_frame(
    avatar: &mut Mut<Avatar>,
    frame: &BlendshapeFrame,
    model: Option<&AvatarPackage>,
    head: bool,
) {
    let drive = AvatarDrive::Blendshapes(package_weights(frame, model));
    if avatar.drive != drive {
        avatar.drive = drive;
    }
    if head && let Some(angles) = frame.head {
        let rotation = head_rotation(angles);
        if avatar.head_pose.rotation != rotation {
            avatar.head_pose.rotation = rotation;
        }
    }
}

/// A recorded Live Link Face clip as an asset (loaded from `.csv` files by
/// [`LiveLinkClipLoader`], or `Assets::add` of a clip read elsewhere).
#[derive(Asset, TypePath, Clone, Debug)]
pub struct LiveLinkClip(pub CsvClip);

/// Logs a clip's parse warnings (malformed lines skipped, unknown columns,
/// an inferred frame rate): the first [`MAX_LOGGED_WARNINGS`], then a count.
pub fn log_clip_warnings(path: &Path, clip: &CsvClip) {
    let warnings = clip.warnings();
    for w in warnings.iter().take(MAX_LOGGED_WARNINGS) {
        warn!("{w}");
    }
    if warnings.len() > MAX_LOGGED_WARNINGS {
        warn!(
            "{}: {} more warnings not shown",
            path.display(),
            warnings.len() - MAX_LOGGED_WARNINGS
        );
    }
}

/// Loads Live Link Face CSV files (`.csv`) as [`LiveLinkClip`]s, with the
/// frame rate inferred and linear interpolation ([`CsvOptions::default`]).
/// A file with no header or no valid row fails to load, naming the file.
#[derive(TypePath, Debug, Default, Clone, Copy)]
pub struct LiveLinkClipLoader;

/// Why a clip did not load.
#[derive(Debug, thiserror::Error)]
pub enum LiveLinkClipError {
    /// The bytes could not be read.
    #[error("{path}: cannot read the clip: {source}")]
    Read {
        /// The asset path.
        path: String,
        /// The reader's error.
        source: std::io::Error,
    },
    /// The clip is not a usable Live Link Face CSV.
    #[error("{0}")]
    Parse(String),
}

impl AssetLoader for LiveLinkClipLoader {
    type Asset = LiveLinkClip;
    type Settings = ();
    type Error = LiveLinkClipError;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        _settings: &(),
        load_context: &mut LoadContext<'_>,
    ) -> Result<LiveLinkClip, LiveLinkClipError> {
        let path = load_context.path().to_string();
        let mut bytes = Vec::new();
        reader
            .read_to_end(&mut bytes)
            .await
            .map_err(|source| LiveLinkClipError::Read {
                path: path.clone(),
                source,
            })?;
        let text = String::from_utf8_lossy(&bytes);
        let clip = CsvClip::parse(&text, Path::new(&path), &CsvOptions::default())
            .map_err(|e| LiveLinkClipError::Parse(e.to_string()))?;
        log_clip_warnings(Path::new(&path), &clip);
        Ok(LiveLinkClip(clip))
    }

    fn extensions(&self) -> &[&str] {
        &["csv"]
    }
}

/// Plays a [`LiveLinkClip`] into the avatar on the same entity.
#[derive(Component, Clone, Debug)]
pub struct LiveLinkCsvDrive {
    /// The clip.
    pub clip: Handle<LiveLinkClip>,
    /// Wrap around at the end (else hold the last row).
    pub looping: bool,
    /// Clip seconds per second of Bevy's (virtual) `Time`; negative plays
    /// backwards.
    pub speed: f32,
    /// Advance with `Time` (else stay at [`LiveLinkCsvDrive::position`],
    /// which can then be set by hand).
    pub playing: bool,
    /// The clip time shown, seconds: in `[0, duration)` when looping, else
    /// in `[0, duration]` (the last row is held past its time).
    pub position: f64,
    /// Turn the avatar's head by the clip's head rotation, where it has
    /// one.
    pub head: bool,
}

impl LiveLinkCsvDrive {
    /// Plays `clip` from its start, looping, at speed 1, turning the head.
    pub fn new(clip: Handle<LiveLinkClip>) -> Self {
        LiveLinkCsvDrive {
            clip,
            looping: true,
            speed: 1.0,
            playing: true,
            position: 0.0,
            head: true,
        }
    }
}

/// Advances every [`LiveLinkCsvDrive`] by `Time`'s delta and applies its
/// frame.
pub fn play_csv_drives(
    mut commands: Commands,
    time: Res<Time>,
    clips: Res<Assets<LiveLinkClip>>,
    models: Res<Assets<AvatarPackage>>,
    mut drives: Query<(
        Entity,
        &mut LiveLinkCsvDrive,
        &mut Avatar,
        Option<&LiveLinkFrame>,
    )>,
) {
    for (entity, mut drive, mut avatar, shown) in &mut drives {
        let Some(LiveLinkClip(clip)) = clips.get(&drive.clip) else {
            continue;
        };
        let duration = clip.duration();
        if drive.playing {
            let step = time.delta_secs_f64() * drive.speed as f64;
            if step.is_finite() {
                drive.position += step;
            }
        }
        let position = if !drive.position.is_finite() {
            0.0
        } else if drive.looping {
            drive.position.rem_euclid(duration)
        } else {
            drive.position.clamp(0.0, duration)
        };
        if drive.position != position {
            drive.position = position;
        }
        let frame = clip.sample(position, drive.looping, 1.0);
        let model = models.get(&avatar.package);
        apply_frame(&mut avatar, &frame, model, drive.head);
        if shown.map(|s| &s.0) != Some(&frame) {
            commands.entity(entity).insert(LiveLinkFrame(frame));
        }
    }
}

/// Listens for Live Link Face packets on a UDP port and drives the avatar
/// on the same entity with the newest one (older packets that arrived
/// between two frames are dropped). Until the first packet the avatar's
/// drive is left alone.
#[derive(Component, Clone, Debug, PartialEq, Eq)]
pub struct LiveLinkUdpDrive {
    /// The port, on every IPv4 interface (the app's default is
    /// [`travatar_core::drive::DEFAULT_PORT`], 11111; 0 picks a free one,
    /// see [`LiveLinkUdpState::local_addr`]).
    pub port: u16,
    /// Turn the avatar's head by the packets' head rotation.
    pub head: bool,
    /// Hold the last applied packet: packets are still received (and the
    /// newest kept), but applied only once this is off again (e.g. to
    /// render a stream frame by frame, headless).
    pub paused: bool,
}

impl LiveLinkUdpDrive {
    /// Listens on `port`, turning the head.
    pub fn new(port: u16) -> Self {
        LiveLinkUdpDrive {
            port,
            head: true,
            paused: false,
        }
    }
}

/// Why a [`LiveLinkUdpDrive`] has no socket.
#[derive(Debug, thiserror::Error)]
#[error("cannot listen for Live Link packets on UDP port {port}")]
pub struct LiveLinkBindError {
    /// The port asked for.
    pub port: u16,
    /// The operating system's error.
    #[source]
    pub error: std::io::Error,
}

/// The socket of a [`LiveLinkUdpDrive`] (inserted by
/// [`receive_udp_drives`]; remade when the port changes).
#[derive(Component)]
pub struct LiveLinkUdpState {
    port: u16,
    receiver: Result<LiveLinkReceiver, LiveLinkBindError>,
    last: Option<(BlendshapeFrame, Instant)>,
    malformed_reported: u64,
    last_warning: Option<Instant>,
}

impl LiveLinkUdpState {
    fn bind(port: u16) -> LiveLinkUdpState {
        LiveLinkUdpState {
            port,
            receiver: LiveLinkReceiver::bind(port)
                .map_err(|error| LiveLinkBindError { port, error }),
            last: None,
            malformed_reported: 0,
            last_warning: None,
        }
    }

    /// The bound address (with the actual port), or why there is no socket.
    pub fn local_addr(&self) -> Result<SocketAddr, &LiveLinkBindError> {
        self.receiver.as_ref().map(LiveLinkReceiver::local_addr)
    }

    /// The frame of the last packet applied, if any.
    pub fn last_frame(&self) -> Option<&BlendshapeFrame> {
        self.last.as_ref().map(|(f, _)| f)
    }

    /// Packets decoded and packets skipped as malformed so far.
    pub fn counts(&self) -> (u64, u64) {
        match &self.receiver {
            Ok(r) => {
                let s = r.stats();
                (s.packets, s.malformed)
            }
            Err(_) => (0, 0),
        }
    }
}

/// Binds the socket of each new [`LiveLinkUdpDrive`] (an error is logged
/// once), reports malformed packets (rate-limited) and applies the newest
/// packet's frame.
pub fn receive_udp_drives(
    mut commands: Commands,
    models: Res<Assets<AvatarPackage>>,
    mut drives: Query<(
        Entity,
        &LiveLinkUdpDrive,
        &mut Avatar,
        Option<&mut LiveLinkUdpState>,
    )>,
) {
    for (entity, drive, mut avatar, state) in &mut drives {
        let Some(mut state) = state.filter(|s| s.port == drive.port) else {
            let state = LiveLinkUdpState::bind(drive.port);
            match &state.receiver {
                Ok(r) => info!(
                    "avatar {entity}: listening for Live Link on {}",
                    r.local_addr()
                ),
                Err(e) => error!("avatar {entity}: {}", report(e)),
            }
            commands.entity(entity).insert(state);
            continue;
        };
        let state = &mut *state;
        let Ok(receiver) = &state.receiver else {
            continue;
        };
        let stats = receiver.stats();
        if stats.malformed > state.malformed_reported
            && state
                .last_warning
                .is_none_or(|t| t.elapsed() >= WARNING_INTERVAL)
        {
            let n = stats.malformed - state.malformed_reported;
            warn!(
                "avatar {entity}: {n} malformed Live Link packet(s) skipped; the last: {}",
                stats.last_error.as_deref().unwrap_or("(no reason kept)")
            );
            state.malformed_reported = stats.malformed;
            state.last_warning = Some(Instant::now());
        }
        if !drive.paused
            && let Some((packet, at)) = receiver.latest_packet()
            && state.last.is_none_or(|(_, t)| t != at)
        {
            let frame = packet.to_frame();
            state.last = Some((frame, at));
            commands.entity(entity).insert(LiveLinkFrame(frame));
        }
        // Applied every frame: the mapping changes when the model loads.
        if let Some((frame, _)) = &state.last {
            let model = models.get(&avatar.package);
            apply_frame(&mut avatar, frame, model, drive.head);
        }
    }
}

/// Registers [`LiveLinkClip`] and its loader, and plays
/// [`LiveLinkCsvDrive`]s and [`LiveLinkUdpDrive`]s into their avatars.
pub struct LiveLinkDrivePlugin;

impl Plugin for LiveLinkDrivePlugin {
    fn build(&self, app: &mut App) {
        configure_sets(app);
        app.init_asset::<LiveLinkClip>()
            .register_asset_loader(LiveLinkClipLoader)
            .add_systems(
                PostUpdate,
                (play_csv_drives, receive_udp_drives).in_set(TravatarSystems::Drive),
            );
    }
}
