//! Live Link Face recorded CSV: parse, sample, write.
//!
//! The app (Epic Games' Live Link Face for iOS) records one CSV per take:
//!
//! ```text
//! Timecode,BlendShapeCount,EyeBlinkLeft,...,TongueOut,HeadYaw,HeadPitch,HeadRoll,LeftEyeYaw,...,RightEyeRoll
//! 12:27:47:47.169,61,0.0000000000,...
//! ```
//!
//! - Columns are matched by name, ASCII case-insensitively, in any order
//!   ([`super::arkit`]). A blendshape column the file lacks is 0 in every
//!   frame; head or eye rotations are `None` when the file has none of their
//!   three columns (a missing one of three is 0). Unknown columns are ignored,
//!   with one warning that lists them. `BlendShapeCount` is not needed and
//!   not checked.
//! - `Timecode` is `HH:MM:SS:FF.fff` (a `;` before `FF`, as drop-frame
//!   timecode writes it, is accepted too) at the recording's frame rate. The
//!   digits after the dot are a fraction *of a frame* (a sub-frame), not
//!   milliseconds: in a public recording consecutive rows read
//!   `...:47.169`, `...:49.169`, `...:51.168` (`FF` steps by 2 at 60 fps
//!   while the fraction hardly moves), so the time in seconds is
//!   `3600 HH + 60 MM + SS + (FF + 0.fff) / fps`. A clip's times are
//!   relative to its first row (which is at 0 s); a timecode that jumps back
//!   by more than 12 hours is taken to have crossed midnight.
//! - The frame rate is [`CsvOptions::fps`] when given. Otherwise it is
//!   inferred: `max FF + 1` over the valid rows, rounded up to the nearest
//!   common rate of [`COMMON_RATES`] (a 60 fps take recorded every other
//!   frame may never show `FF = 59`), or `max FF + 1` itself above 240. A
//!   clip shorter than one second of timecode may not show its largest `FF`:
//!   pass the rate then (the clip warns).
//! - A malformed line (wrong number of cells, a bad timecode, a value that is
//!   not a finite number, a time not after the previous row's) is skipped with
//!   a warning naming the file and line, collected in [`CsvClip::warnings`].
//!   A file with no header (no `Timecode` column) or no valid row is an error
//!   naming the file.
//!
//! Sampling ([`CsvClip::sample`]) interpolates linearly between the two rows
//! around the time (or takes the nearest row, [`Interpolation::Nearest`]).
//! The clip lasts [`CsvClip::duration`]: from its first row to one frame
//! (`1 / fps`) after its last, so N rows at the frame rate last `N / fps`;
//! when looping, that last frame interval blends the last row back into the
//! first.

use super::BlendshapeFrame;
use super::arkit;
use crate::dataset::{Blendshapes, FrameRecord};
use crate::{Error, Result};
use std::fmt::Write as _;
use std::path::Path;

/// Frame rates the inference rounds up to (see the module docs).
pub const COMMON_RATES: [f64; 13] = [
    15.0, 20.0, 24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 72.0, 90.0, 100.0, 120.0, 240.0,
];

/// At most this many per-line warnings are kept; the rest are counted in one
/// last warning.
pub const MAX_LINE_WARNINGS: usize = 50;

/// How [`CsvClip::sample`] fills the time between two rows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Interpolation {
    /// The row nearest in time.
    Nearest,
    /// Linear blend of the rows before and after (weights, rotations).
    #[default]
    Linear,
}

/// Options of [`CsvClip::parse`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CsvOptions {
    /// The recording's frame rate (frames per second of `FF` in the
    /// timecode); `None` infers it (see the module docs).
    pub fps: Option<f64>,
    /// The clip's interpolation for [`CsvClip::sample`].
    pub interpolation: Interpolation,
}

/// A timecode `HH:MM:SS:FF.fff`, its parts as written.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timecode {
    /// Hours.
    pub hours: u32,
    /// Minutes (0..60).
    pub minutes: u32,
    /// Seconds (0..60).
    pub seconds: u32,
    /// Frame within the second (`FF`).
    pub frame: u32,
    /// Fraction of a frame (`0.fff`), in `[0, 1)`.
    pub subframe: f64,
}

impl Timecode {
    /// Parses `HH:MM:SS:FF` with an optional `.fff` sub-frame fraction (or
    /// `HH:MM:SS;FF...`). Checks minutes and seconds below 60; the frame is
    /// checked against the rate by [`Timecode::to_seconds`]'s callers.
    pub fn parse(s: &str) -> std::result::Result<Timecode, String> {
        let s = s.trim();
        let bad = || format!("timecode {s:?} is not HH:MM:SS:FF[.fff]");
        let (hms, ff) = s.rsplit_once([':', ';']).ok_or_else(bad)?;
        let mut parts = hms.split(':');
        let num = |p: Option<&str>| -> std::result::Result<u32, String> {
            let p = p.ok_or_else(bad)?;
            if p.is_empty() || !p.bytes().all(|b| b.is_ascii_digit()) {
                return Err(bad());
            }
            p.parse().map_err(|_| bad())
        };
        let hours = num(parts.next())?;
        let minutes = num(parts.next())?;
        let seconds = num(parts.next())?;
        if parts.next().is_some() {
            return Err(bad());
        }
        let (frame, frac) = match ff.split_once('.') {
            Some((f, d)) => (f, Some(d)),
            None => (ff, None),
        };
        let frame = num(Some(frame))?;
        let subframe = match frac {
            None => 0.0,
            Some(d) => {
                if d.is_empty() || !d.bytes().all(|b| b.is_ascii_digit()) {
                    return Err(bad());
                }
                format!("0.{d}").parse::<f64>().map_err(|_| bad())?
            }
        };
        if minutes >= 60 || seconds >= 60 {
            return Err(format!(
                "timecode {s:?}: minutes and seconds must be below 60"
            ));
        }
        Ok(Timecode {
            hours,
            minutes,
            seconds,
            frame,
            subframe,
        })
    }

    /// Seconds since `00:00:00:00` at `fps` frames per second.
    pub fn to_seconds(&self, fps: f64) -> f64 {
        (self.hours as f64) * 3600.0
            + (self.minutes as f64) * 60.0
            + self.seconds as f64
            + (self.frame as f64 + self.subframe) / fps
    }

    /// The timecode of `seconds` (>= 0) at `fps` (hours wrap at 24; the
    /// sub-frame fraction is kept to 3 digits when written).
    pub fn from_seconds(seconds: f64, fps: f64) -> Timecode {
        let s = seconds.max(0.0);
        let mut whole = s.floor();
        let mut f = (s - whole) * fps;
        // Snap values a hair below a frame boundary (float error) onto it.
        if (f - f.round()).abs() < 1e-6 {
            f = f.round();
        }
        if f >= fps {
            whole += 1.0;
            f = 0.0;
        }
        let frame = f.floor();
        let w = whole as u64;
        Timecode {
            hours: ((w / 3600) % 24) as u32,
            minutes: ((w / 60) % 60) as u32,
            seconds: (w % 60) as u32,
            frame: frame as u32,
            subframe: (f - frame).clamp(0.0, 1.0),
        }
    }
}

impl std::fmt::Display for Timecode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let milli = ((self.subframe * 1000.0).round() as u32).min(999);
        write!(
            f,
            "{:02}:{:02}:{:02}:{:02}.{milli:03}",
            self.hours, self.minutes, self.seconds, self.frame
        )
    }
}

/// The frame rate inferred from the largest `FF` seen (module docs).
pub fn infer_fps(max_frame: u32) -> f64 {
    let need = max_frame as f64 + 1.0;
    COMMON_RATES
        .iter()
        .copied()
        .find(|&r| r >= need)
        .unwrap_or(need)
}

/// A recorded clip: rows of blendshape frames at increasing times.
#[derive(Clone, Debug, PartialEq)]
pub struct CsvClip {
    /// One frame per row; `frame.time` is the row's time (s) from the first.
    frames: Vec<BlendshapeFrame>,
    fps: f64,
    fps_inferred: bool,
    /// Absolute time (s since 00:00:00:00) of the first row.
    start: f64,
    interpolation: Interpolation,
    missing: Vec<&'static str>,
    warnings: Vec<String>,
}

/// What a header column holds.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Col {
    Timecode,
    Count,
    Weight(usize),
    Head(usize),
    Eye(usize, usize),
    Ignored,
}

/// Collects per-line warnings up to [`MAX_LINE_WARNINGS`].
struct Warnings {
    list: Vec<String>,
    dropped: usize,
}

impl Warnings {
    fn line(&mut self, path: &Path, line: usize, msg: String) {
        if self.list.len() < MAX_LINE_WARNINGS {
            self.list.push(format!(
                "{}: line {line}: {msg}; line skipped",
                path.display()
            ));
        } else {
            self.dropped += 1;
        }
    }
}

fn cells(line: &str) -> Vec<&str> {
    let mut v: Vec<&str> = line
        .split(',')
        .map(|c| c.trim().trim_matches('"').trim())
        .collect();
    while v.last() == Some(&"") {
        v.pop();
    }
    v
}

struct Row {
    line: usize,
    tc: Timecode,
    frame: BlendshapeFrame,
}

impl CsvClip {
    /// Reads and parses a Live Link Face CSV file.
    pub fn load(path: &Path, options: &CsvOptions) -> Result<CsvClip> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        CsvClip::parse(&text, path, options)
    }

    /// Parses Live Link Face CSV text (module docs); `path` names the file
    /// in warnings and errors.
    pub fn parse(text: &str, path: &Path, options: &CsvOptions) -> Result<CsvClip> {
        if let Some(fps) = options.fps
            && !(fps.is_finite() && fps > 0.0)
        {
            return Err(Error::invalid(format!(
                "frame rate {fps} for {}: expected a positive number",
                path.display()
            )));
        }
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
        let (header_line, header) = lines
            .by_ref()
            .find(|(_, l)| !l.trim().trim_start_matches('\u{feff}').is_empty())
            .ok_or_else(|| Error::format(path, "empty file: no Live Link Face CSV header"))?;
        let header = cells(header.trim_start_matches('\u{feff}'));
        let mut warnings = Vec::new();
        let mut unknown = Vec::new();
        let mut seen = Vec::new();
        let cols: Vec<Col> = header
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let col = if name.eq_ignore_ascii_case("Timecode") {
                    Col::Timecode
                } else if name.eq_ignore_ascii_case("BlendShapeCount") {
                    Col::Count
                } else if let Some(i) = arkit::index(name) {
                    Col::Weight(i)
                } else if let Some(a) = arkit::head_index(name) {
                    Col::Head(a)
                } else if let Some((e, a)) = arkit::eye_index(name) {
                    Col::Eye(e, a)
                } else {
                    unknown.push(name.to_string());
                    Col::Ignored
                };
                if col != Col::Ignored {
                    if seen.contains(&col) {
                        warnings.push(format!(
                            "{}: line {header_line}: column {} ({name:?}) repeats an earlier column; the first is used",
                            path.display(),
                            k + 1
                        ));
                        return Col::Ignored;
                    }
                    seen.push(col);
                }
                col
            })
            .collect();
        let Some(tc_col) = cols.iter().position(|c| *c == Col::Timecode) else {
            return Err(Error::format(
                path,
                format!(
                    "line {header_line}: no Timecode column: not a Live Link Face CSV header (expected Timecode,BlendShapeCount,<blendshape names>)"
                ),
            ));
        };
        if !unknown.is_empty() {
            warnings.push(format!(
                "{}: line {header_line}: ignoring {} unknown column(s): {}",
                path.display(),
                unknown.len(),
                unknown.join(", ")
            ));
        }
        let has_head = cols.iter().any(|c| matches!(c, Col::Head(_)));
        let has_eyes = cols.iter().any(|c| matches!(c, Col::Eye(..)));
        let missing: Vec<&'static str> = (0..arkit::COUNT)
            .filter(|i| !cols.contains(&Col::Weight(*i)))
            .map(|i| arkit::NAMES[i])
            .collect();

        let mut w = Warnings {
            list: warnings,
            dropped: 0,
        };
        let mut rows = Vec::new();
        let mut skipped = 0usize;
        for (at, line) in lines {
            if line.trim().is_empty() {
                continue;
            }
            let c = cells(line);
            if c.len() != cols.len() {
                w.line(
                    path,
                    at,
                    format!("{} cells, the header has {}", c.len(), cols.len()),
                );
                skipped += 1;
                continue;
            }
            let tc = match Timecode::parse(c[tc_col]) {
                Ok(tc) => tc,
                Err(m) => {
                    w.line(path, at, m);
                    skipped += 1;
                    continue;
                }
            };
            let mut frame = BlendshapeFrame {
                head: has_head.then_some([0.0; 3]),
                eyes: has_eyes.then_some([[0.0; 3]; 2]),
                ..BlendshapeFrame::default()
            };
            let mut bad = None;
            for (k, col) in cols.iter().enumerate() {
                let slot = match *col {
                    Col::Weight(i) => &mut frame.weights[i],
                    Col::Head(a) => &mut frame.head.as_mut().expect("has head")[a],
                    Col::Eye(e, a) => &mut frame.eyes.as_mut().expect("has eyes")[e][a],
                    _ => continue,
                };
                match c[k].parse::<f32>() {
                    Ok(v) if v.is_finite() => *slot = v,
                    _ => {
                        bad = Some(format!(
                            "column {} ({}): {:?} is not a finite number",
                            k + 1,
                            header[k],
                            c[k]
                        ));
                        break;
                    }
                }
            }
            if let Some(m) = bad {
                w.line(path, at, m);
                skipped += 1;
                continue;
            }
            rows.push(Row {
                line: at,
                tc,
                frame,
            });
        }
        if rows.is_empty() {
            return Err(Error::format(
                path,
                format!("no valid rows ({skipped} malformed line(s) skipped)"),
            ));
        }

        let max_frame = rows.iter().map(|r| r.tc.frame).max().unwrap_or(0);
        let (fps, fps_inferred) = match options.fps {
            Some(f) => (f, false),
            None => (infer_fps(max_frame), true),
        };
        if fps_inferred {
            let first = &rows[0].tc;
            let one_second = rows.iter().all(|r| {
                (r.tc.hours, r.tc.minutes, r.tc.seconds)
                    == (first.hours, first.minutes, first.seconds)
            });
            if one_second {
                w.list.push(format!(
                    "{}: frame rate inferred as {fps} from frames up to {max_frame} within one second of timecode; pass the rate if that is wrong",
                    path.display()
                ));
            }
        }

        let mut frames: Vec<BlendshapeFrame> = Vec::with_capacity(rows.len());
        let mut start = None;
        let mut day = 0.0;
        let mut prev_abs = f64::NEG_INFINITY;
        for row in rows {
            if row.tc.frame as f64 >= fps {
                w.line(
                    path,
                    row.line,
                    format!(
                        "frame {} of timecode {} is not below the frame rate {fps}",
                        row.tc.frame, row.tc
                    ),
                );
                continue;
            }
            let mut abs = row.tc.to_seconds(fps) + day;
            if abs < prev_abs - 43_200.0 {
                day += 86_400.0;
                abs += 86_400.0;
            }
            if abs <= prev_abs {
                w.line(
                    path,
                    row.line,
                    format!("timecode {} is not after the previous row's", row.tc),
                );
                continue;
            }
            prev_abs = abs;
            let s = *start.get_or_insert(abs);
            let mut frame = row.frame;
            frame.time = abs - s;
            frames.push(frame);
        }
        if w.dropped > 0 {
            w.list.push(format!(
                "{}: {} more malformed line(s) skipped",
                path.display(),
                w.dropped
            ));
        }
        let Some(start) = start else {
            return Err(Error::format(
                path,
                "no valid rows (every row's frame is not below the frame rate)",
            ));
        };
        Ok(CsvClip {
            frames,
            fps,
            fps_inferred,
            start,
            interpolation: options.interpolation,
            missing,
            warnings: w.list,
        })
    }

    /// A clip from frames at increasing `time`s (s; the first becomes 0) at
    /// `fps` (the rate of the timecode [`CsvClip::to_csv`] writes and of the
    /// last frame's duration), starting at timecode `00:00:00:00`.
    pub fn from_frames(frames: Vec<BlendshapeFrame>, fps: f64) -> Result<CsvClip> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(Error::invalid(format!(
                "frame rate {fps}: expected a positive number"
            )));
        }
        let Some(t0) = frames.first().map(|f| f.time) else {
            return Err(Error::invalid("a clip needs at least one frame"));
        };
        let mut frames = frames;
        for (i, f) in frames.iter_mut().enumerate() {
            f.time -= t0;
            if !f.time.is_finite() {
                return Err(Error::invalid(format!("frame {i}: time is not finite")));
            }
        }
        if let Some(i) = frames.windows(2).position(|p| p[1].time <= p[0].time) {
            return Err(Error::invalid(format!(
                "frame {}: time {} s is not after the previous frame's {} s",
                i + 1,
                frames[i + 1].time,
                frames[i].time
            )));
        }
        Ok(CsvClip {
            frames,
            fps,
            fps_inferred: false,
            start: 0.0,
            interpolation: Interpolation::Linear,
            missing: Vec::new(),
            warnings: Vec::new(),
        })
    }

    /// The rows, in time order; `time` from 0.
    pub fn frames(&self) -> &[BlendshapeFrame] {
        &self.frames
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Always false: a clip has at least one row.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The frame rate (given or inferred).
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// Whether [`CsvClip::fps`] was inferred from the timecodes.
    pub fn fps_inferred(&self) -> bool {
        self.fps_inferred
    }

    /// Timecode of the first row, in seconds since `00:00:00:00`.
    pub fn start_seconds(&self) -> f64 {
        self.start
    }

    /// The interpolation [`CsvClip::sample`] uses.
    pub fn interpolation(&self) -> Interpolation {
        self.interpolation
    }

    /// Sets the interpolation [`CsvClip::sample`] uses.
    pub fn set_interpolation(&mut self, interpolation: Interpolation) {
        self.interpolation = interpolation;
    }

    /// The ARKit blendshapes the file has no column for (0 throughout).
    pub fn missing_channels(&self) -> &[&'static str] {
        &self.missing
    }

    /// What parsing skipped or ignored, one message each, naming the file
    /// and line: for the caller to log.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The clip-time window `(start, end)` of length `seconds` (the whole
    /// clip when it is shorter) whose rows have the largest mean total
    /// blendshape weight: where the face moves most, for a demo to show.
    /// The earliest such window wins a tie.
    pub fn most_expressive(&self, seconds: f64) -> (f64, f64) {
        let d = self.duration();
        if !(seconds.is_finite() && seconds > 0.0) || seconds >= d {
            return (0.0, d);
        }
        let n = ((seconds * self.fps).round() as usize).clamp(1, self.frames.len());
        let total = |f: &BlendshapeFrame| f.weights.iter().map(|&w| f64::from(w)).sum::<f64>();
        let sums: Vec<f64> = self.frames.iter().map(total).collect();
        let mut window: f64 = sums[..n].iter().sum();
        let (mut best, mut at) = (window, 0usize);
        for i in n..sums.len() {
            window += sums[i] - sums[i - n];
            if window > best + 1e-9 {
                (best, at) = (window, i + 1 - n);
            }
        }
        let start = self.frames[at].time;
        (start, (start + seconds).min(d))
    }

    /// Length in seconds: the last row's time plus one frame (`1 / fps`).
    pub fn duration(&self) -> f64 {
        self.frames.last().map_or(0.0, |f| f.time) + 1.0 / self.fps
    }

    /// The frame at playback time `t` (s) played at `speed` (1 = as
    /// recorded; negative plays backwards): clip time `t * speed`, wrapped
    /// into `[0, duration)` when `looping`, else clamped to the first and
    /// last rows. Uses the clip's [`Interpolation`]; `time` of the result is
    /// the clip time. A non-finite clip time samples the first row.
    pub fn sample(&self, t: f64, looping: bool, speed: f32) -> BlendshapeFrame {
        self.sample_with(t, looping, speed, self.interpolation)
    }

    /// [`CsvClip::sample`] with the given interpolation.
    pub fn sample_with(
        &self,
        t: f64,
        looping: bool,
        speed: f32,
        interpolation: Interpolation,
    ) -> BlendshapeFrame {
        let n = self.frames.len();
        let last = self.frames[n - 1].time;
        let mut local = t * speed as f64;
        if !local.is_finite() {
            local = 0.0;
        }
        if looping {
            local = local.rem_euclid(self.duration());
        } else {
            local = local.clamp(0.0, last);
        }
        // Index of the last row at or before `local` (row 0 is at 0).
        let i = self
            .frames
            .partition_point(|f| f.time <= local)
            .saturating_sub(1);
        let (a, b, s) = if i + 1 < n {
            let (a, b) = (&self.frames[i], &self.frames[i + 1]);
            (a, b, (local - a.time) / (b.time - a.time))
        } else if looping && local > last {
            let (a, b) = (&self.frames[n - 1], &self.frames[0]);
            (a, b, (local - last) / (self.duration() - last))
        } else {
            let a = &self.frames[i];
            (a, a, 0.0)
        };
        let s = s.clamp(0.0, 1.0) as f32;
        let mut out = match interpolation {
            Interpolation::Linear => BlendshapeFrame::lerp(a, b, s),
            Interpolation::Nearest => {
                if s < 0.5 {
                    *a
                } else {
                    *b
                }
            }
        };
        out.time = local;
        out
    }

    /// The clip as a Live Link Face CSV: the app's header (all 52
    /// blendshapes and 9 rotations; rotations the clip lacks are written as
    /// 0), `BlendShapeCount` 61, timecodes from [`CsvClip::start_seconds`]
    /// at [`CsvClip::fps`].
    pub fn to_csv(&self) -> String {
        let mut s = String::from("Timecode,BlendShapeCount");
        for n in arkit::NAMES
            .iter()
            .chain(arkit::HEAD_NAMES.iter())
            .chain(arkit::EYE_NAMES.iter().flatten())
        {
            s.push(',');
            s.push_str(n);
        }
        s.push('\n');
        for f in &self.frames {
            let tc = Timecode::from_seconds(self.start + f.time, self.fps);
            let _ = write!(s, "{tc},61");
            let head = f.head.unwrap_or([0.0; 3]);
            let eyes = f.eyes.unwrap_or([[0.0; 3]; 2]);
            for v in f
                .weights
                .iter()
                .chain(head.iter())
                .chain(eyes.iter().flatten())
            {
                s.push(',');
                push_number(&mut s, *v);
            }
            s.push('\n');
        }
        s
    }

    /// Writes [`CsvClip::to_csv`] to `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_csv()).map_err(|e| Error::io(path, e))
    }
}

/// Six decimals, trailing zeros dropped (`0.5`, `0`, `-0.123457`).
fn push_number(s: &mut String, v: f32) {
    let mut t = format!("{v:.6}");
    if t.contains('.') {
        while t.ends_with('0') {
            t.pop();
        }
        if t.ends_with('.') {
            t.pop();
        }
    }
    if t == "-0" {
        t = "0".into();
    }
    s.push_str(&t);
}

/// Head rotation `[yaw, pitch, roll]` of a dataset head pose, radians:
/// `R = Ry(yaw) Rx(pitch) Rz(roll)` in the world frame (y up), the
/// convention of the synthetic stage's head motion. Whether the signs match
/// the app's `HeadYaw`/`HeadPitch`/`HeadRoll` is not verified.
pub fn head_angles(pose: &crate::dataset::HeadPose) -> [f32; 3] {
    let r = pose.r;
    let m = glam::Mat3::from_cols_array_2d(&[0, 1, 2].map(|j| [0, 1, 2].map(|i| r[i][j] as f32)));
    let (yaw, pitch, roll) = glam::Quat::from_mat3(&m).to_euler(glam::EulerRot::YXZ);
    [yaw, pitch, roll]
}

/// A Live Link Face clip from a dataset's `blendshapes.csv` (and its
/// `frames.jsonl` records, for the frame times and head poses), resampled
/// at `fps` (e.g. 60) by linear interpolation between the dataset's frames.
///
/// Names are matched case-insensitively to the 52 ARKit names (the
/// dataset's camelCase `jawOpen` is the clip's `JawOpen`); blendshapes the
/// dataset lacks are 0, and names that are not ARKit's are dropped with a
/// warning in [`CsvClip::warnings`]. Head rotations come from the frames'
/// `head_pose` ([`head_angles`]) when every frame has one, else the clip has
/// none; eye rotations are absent. Every row of `blendshapes` must name a
/// frame of `frames`.
pub fn from_dataset_blendshapes(
    blendshapes: &Blendshapes,
    frames: &[FrameRecord],
    fps: f64,
) -> Result<CsvClip> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(Error::invalid(format!(
            "frame rate {fps}: expected a positive number"
        )));
    }
    let map: Vec<Option<usize>> = blendshapes.names.iter().map(|n| arkit::index(n)).collect();
    let unknown: Vec<&str> = blendshapes
        .names
        .iter()
        .zip(&map)
        .filter(|(_, m)| m.is_none())
        .map(|(n, _)| n.as_str())
        .collect();
    let by_index: std::collections::HashMap<u64, &FrameRecord> =
        frames.iter().map(|r| (r.index, r)).collect();
    let mut src = Vec::with_capacity(blendshapes.rows.len());
    for (frame, w) in &blendshapes.rows {
        let rec = by_index.get(frame).ok_or_else(|| {
            Error::invalid(format!(
                "blendshapes.csv row of frame {frame}: no such frame in frames.jsonl"
            ))
        })?;
        let mut f = BlendshapeFrame {
            time: rec.time,
            head: rec.head_pose.as_ref().map(head_angles),
            ..BlendshapeFrame::default()
        };
        for (v, m) in w.iter().zip(&map) {
            if let Some(i) = m {
                f.weights[*i] = *v;
            }
        }
        src.push(f);
    }
    if src.is_empty() {
        return Err(Error::invalid("blendshapes.csv has no rows"));
    }
    if src.iter().any(|f| f.head.is_none()) {
        for f in &mut src {
            f.head = None;
        }
    }
    src.sort_by(|a, b| a.time.total_cmp(&b.time));
    let t0 = src[0].time;
    let span = src[src.len() - 1].time - t0;
    let n = (span * fps + 1e-6).floor() as usize + 1;
    let mut j = 0;
    let out: Vec<BlendshapeFrame> = (0..n)
        .map(|k| {
            let t = t0 + k as f64 / fps;
            while j + 1 < src.len() && src[j + 1].time <= t {
                j += 1;
            }
            let mut f = if j + 1 < src.len() {
                let (a, b) = (&src[j], &src[j + 1]);
                let s = ((t - a.time) / (b.time - a.time)).clamp(0.0, 1.0) as f32;
                BlendshapeFrame::lerp(a, b, s)
            } else {
                src[j]
            };
            f.time = k as f64 / fps;
            f
        })
        .collect();
    let mut clip = CsvClip::from_frames(out, fps)?;
    clip.missing = (0..arkit::COUNT)
        .filter(|i| !map.contains(&Some(*i)))
        .map(|i| arkit::NAMES[i])
        .collect();
    if !unknown.is_empty() {
        clip.warnings.push(format!(
            "blendshapes.csv: dropping {} name(s) that are not ARKit blendshapes: {}",
            unknown.len(),
            unknown.join(", ")
        ));
    }
    Ok(clip)
}
