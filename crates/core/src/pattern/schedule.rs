//! Capture schedules: the sequence of light patterns a stage plays, one frame
//! at a time at [`CAPTURE_FPS`], stored as JSON Lines (one [`Frame`] object a
//! line):
//!
//! ```text
//! {"frame":0,"time":0.0,"kind":"group","centre":17,"light":[0.05,1.0,...]}
//! ```
//!
//! # Protocol (TRAvatar section 3.2)
//!
//! Every frame is a group-light frame: seven adjacent lights at full power and
//! every other light at a known low base level. The paper drops the
//! interleaved full-on tracking frames of earlier light-stage captures (Bi et
//! al. 2021) *because* the base level gives the face enough light for its
//! implicit, tracking-free fitting, so [`PlanParams::full_every`] defaults to
//! `None` (no full-on frames), and `travatar-capture plan` follows the paper.
//! Setting it to `Some(m)` makes every frame whose index is a multiple of `m`
//! a full-on frame (frame 0 included), for stages or baselines that track.
//!
//! Group centres are "randomly selected": here in a seeded shuffled cycle, so
//! every light is a centre exactly once per `n_lights` group frames before any
//! repeats, and consecutive cycles never put the same centre twice in a row.
//! The shuffle is a Fisher–Yates over [`ChaCha8Rng`] words with an unbiased
//! bounded draw written here, so a seed gives the same schedule with any
//! version of `rand`.

use super::{Neighbours, check_base, check_group_size, full_on, group};
use crate::{Error, Result, io};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Frames per second of a capture (the paper captures at 20 fps).
pub const CAPTURE_FPS: f64 = 20.0;

/// Time in seconds of frame `index`: `index / CAPTURE_FPS`.
pub fn frame_time(index: u64) -> f64 {
    index as f64 / CAPTURE_FPS
}

/// What a frame's pattern is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrameKind {
    /// A group of adjacent lights at 1.0 around `centre`, the rest at a base level.
    Group,
    /// One light (`centre`) at 1.0, the rest at 0 or a base level.
    Olat,
    /// Every light at 1.0.
    Full,
    /// A pattern reproducing an environment map.
    Env,
}

impl FrameKind {
    /// The name used in schedule files: `group`, `olat`, `full` or `env`.
    pub fn name(self) -> &'static str {
        match self {
            FrameKind::Group => "group",
            FrameKind::Olat => "olat",
            FrameKind::Full => "full",
            FrameKind::Env => "env",
        }
    }
}

/// One frame of a schedule, as one line of the JSON Lines file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Frame index, from 0, consecutive.
    pub frame: u64,
    /// Time in seconds: `frame / CAPTURE_FPS`.
    pub time: f64,
    /// What the pattern is.
    pub kind: FrameKind,
    /// The centre light's index (rig order) for group and OLAT frames; absent
    /// for full-on and environment frames.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centre: Option<usize>,
    /// Intensities in rig order, each in `[0, 1]`.
    pub light: Vec<f32>,
}

impl Frame {
    /// A frame at `index`, with its time at [`CAPTURE_FPS`].
    pub fn new(index: u64, kind: FrameKind, centre: Option<usize>, light: Vec<f32>) -> Frame {
        Frame {
            frame: index,
            time: frame_time(index),
            kind,
            centre,
            light,
        }
    }

    /// Appends this frame as one JSON line (with its newline) to `out`.
    pub fn write_line(&self, out: &mut Vec<u8>) -> Result<()> {
        serde_json::to_writer(&mut *out, self).map_err(|e| {
            Error::invalid(format!(
                "frame {}: cannot be written as JSON: {e}",
                self.frame
            ))
        })?;
        out.push(b'\n');
        Ok(())
    }

    /// Checks this frame as frame `index` of a schedule for `n_lights` lights.
    pub fn validate(&self, index: u64, n_lights: usize) -> std::result::Result<(), String> {
        if self.frame != index {
            return Err(format!(
                "frame number {} where {index} was expected (frames are numbered consecutively from 0)",
                self.frame
            ));
        }
        let t = frame_time(index);
        if !self.time.is_finite() || (self.time - t).abs() > 1e-6 {
            return Err(format!(
                "frame {index}: time {} s does not match frame {index} at {CAPTURE_FPS} fps ({t} s)",
                self.time
            ));
        }
        if self.light.len() != n_lights {
            return Err(format!(
                "frame {index}: light has {} intensities, the rig has {n_lights} lights",
                self.light.len()
            ));
        }
        for (j, &v) in self.light.iter().enumerate() {
            if !v.is_finite() || v < 0.0 {
                return Err(format!(
                    "frame {index}: light {j} has intensity {v}, expected a value >= 0"
                ));
            }
            if v > 1.0 {
                return Err(format!(
                    "frame {index}: light {j} has intensity {v}, above 1.0 (a unit at full brightness)"
                ));
            }
        }
        let kind = self.kind;
        match (kind, self.centre) {
            (FrameKind::Group | FrameKind::Olat, None) => {
                return Err(format!(
                    "frame {index}: kind \"{}\" needs a \"centre\" light",
                    kind.name()
                ));
            }
            (FrameKind::Group | FrameKind::Olat, Some(c)) if c >= n_lights => {
                return Err(format!(
                    "frame {index}: centre light {c} is out of range (the rig has {n_lights} lights)"
                ));
            }
            (FrameKind::Group | FrameKind::Olat, Some(c)) if self.light[c] != 1.0 => {
                return Err(format!(
                    "frame {index}: the centre light {c} of a \"{}\" frame is at {}, expected 1.0",
                    kind.name(),
                    self.light[c]
                ));
            }
            (FrameKind::Full | FrameKind::Env, Some(c)) => {
                return Err(format!(
                    "frame {index}: kind \"{}\" has no centre, got \"centre\": {c}",
                    kind.name()
                ));
            }
            _ => {}
        }
        if kind == FrameKind::Full
            && let Some(j) = self.light.iter().position(|&v| v != 1.0)
        {
            return Err(format!(
                "frame {index}: a full-on frame has light {j} at {}, expected 1.0",
                self.light[j]
            ));
        }
        Ok(())
    }
}

/// Most frames a generated schedule may have: 100000 frames, 83 minutes at
/// [`CAPTURE_FPS`] and ten times the paper's 10200-frame capture.
pub const MAX_FRAMES: usize = 100_000;

/// Most light values (frames times lights) a generated schedule may hold:
/// 2^26, about 400 MB of JSON Lines (e.g. 100000 frames of a 671-light rig).
pub const MAX_SCHEDULE_VALUES: usize = 1 << 26;

/// Parameters of a generated schedule.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanParams {
    /// Number of frames (1 to [`MAX_FRAMES`]; frames times lights at most
    /// [`MAX_SCHEDULE_VALUES`]).
    pub frames: usize,
    /// Lights per group frame (the centre and its `group - 1` nearest).
    pub group: usize,
    /// Intensity of the lights outside the group, in `[0, 1]`.
    pub base: f32,
    /// Seed of the centres' order.
    pub seed: u64,
    /// `Some(m)` (m >= 2): every frame with index a multiple of `m` is full-on.
    /// `None` (the paper's protocol): no full-on frames.
    pub full_every: Option<usize>,
}

impl PlanParams {
    /// The paper's protocol for `frames` frames: groups of
    /// [`super::DEFAULT_GROUP`], base [`super::DEFAULT_BASE`], seed 0, no
    /// full-on frames.
    pub fn new(frames: usize) -> PlanParams {
        PlanParams {
            frames,
            group: super::DEFAULT_GROUP,
            base: super::DEFAULT_BASE,
            seed: 0,
            full_every: None,
        }
    }
}

/// An unbiased draw in `0..bound` (`bound >= 1`) from the generator's words.
fn below(rng: &mut ChaCha8Rng, bound: u64) -> u64 {
    let reject = (u64::MAX - bound + 1) % bound;
    let zone = u64::MAX - reject;
    loop {
        let x = rng.next_u64();
        if x <= zone {
            return x % bound;
        }
    }
}

/// Generates a schedule frame by frame (an iterator of [`Frame`]s), so that
/// long schedules need not be held in memory. See the module documentation
/// for the protocol.
pub struct Planner<'a> {
    neighbours: &'a Neighbours,
    params: PlanParams,
    rng: ChaCha8Rng,
    cycle: Vec<u32>,
    /// Next position in `cycle`; `cycle.len()` when a new cycle is due.
    pos: usize,
    /// The previous group frame's centre.
    prev: Option<u32>,
    next: u64,
}

impl<'a> Planner<'a> {
    /// Checks the parameters against the rig behind `neighbours`.
    pub fn new(neighbours: &'a Neighbours, params: PlanParams) -> Result<Planner<'a>> {
        let n = neighbours.n_lights();
        if params.frames == 0 {
            return Err(Error::invalid(
                "a schedule needs at least 1 frame, 0 were asked for",
            ));
        }
        if params.frames > MAX_FRAMES {
            return Err(Error::invalid(format!(
                "{} frames were asked for, more than the maximum of {MAX_FRAMES} frames per schedule \
                 ({:.0} minutes at {CAPTURE_FPS} fps); plan a long session as several schedules",
                params.frames,
                MAX_FRAMES as f64 / CAPTURE_FPS / 60.0
            )));
        }
        if params.frames.saturating_mul(n) > MAX_SCHEDULE_VALUES {
            return Err(Error::invalid(format!(
                "{} frames of {n} lights are {} light values, more than the maximum of \
                 {MAX_SCHEDULE_VALUES} per schedule",
                params.frames,
                params.frames.saturating_mul(n)
            )));
        }
        check_group_size(params.group, n)?;
        check_base(params.base)?;
        if let Some(m) = params.full_every
            && m < 2
        {
            return Err(Error::invalid(format!(
                "full-on frames every {m} frames leave no group frames; use 2 or more"
            )));
        }
        Ok(Planner {
            neighbours,
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            params,
            cycle: (0..n as u32).collect(),
            pos: n,
            prev: None,
            next: 0,
        })
    }

    fn next_centre(&mut self) -> usize {
        let n = self.cycle.len();
        if self.pos == n {
            for i in (1..n).rev() {
                let j = below(&mut self.rng, i as u64 + 1) as usize;
                self.cycle.swap(i, j);
            }
            // No centre twice in a row across a cycle boundary.
            if n > 1 && Some(self.cycle[0]) == self.prev {
                let j = 1 + below(&mut self.rng, n as u64 - 1) as usize;
                self.cycle.swap(0, j);
            }
            self.pos = 0;
        }
        let c = self.cycle[self.pos];
        self.pos += 1;
        self.prev = Some(c);
        c as usize
    }
}

impl Iterator for Planner<'_> {
    type Item = Frame;

    // The patterns cannot fail: `Planner::new` checked group size and base.
    fn next(&mut self) -> Option<Frame> {
        if self.next >= self.params.frames as u64 {
            return None;
        }
        let i = self.next;
        let full = self
            .params
            .full_every
            .is_some_and(|m| i.is_multiple_of(m as u64));
        let frame = if full {
            Frame::new(
                i,
                FrameKind::Full,
                None,
                full_on(self.neighbours.n_lights()).ok()?,
            )
        } else {
            let c = self.next_centre();
            let light = group(self.neighbours, c, self.params.group, self.params.base).ok()?;
            Frame::new(i, FrameKind::Group, Some(c), light)
        };
        self.next += 1;
        Some(frame)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.params.frames - self.next as usize;
        (left, Some(left))
    }
}

/// The whole schedule of `params` for the rig behind `neighbours`.
pub fn plan_schedule(neighbours: &Neighbours, params: PlanParams) -> Result<Vec<Frame>> {
    Ok(Planner::new(neighbours, params)?.collect())
}

/// A schedule as JSON Lines text.
pub fn schedule_to_jsonl(frames: &[Frame]) -> Result<String> {
    let mut out = Vec::new();
    for f in frames {
        f.write_line(&mut out)?;
    }
    String::from_utf8(out).map_err(|e| Error::invalid(e.to_string()))
}

/// Validates a schedule and writes it atomically as JSON Lines; the light
/// count is the first frame's.
pub fn write_schedule(path: &Path, frames: &[Frame]) -> Result<()> {
    let n = frames.first().map(|f| f.light.len()).ok_or_else(|| {
        Error::invalid(format!(
            "refusing to write {}: the schedule has no frames",
            path.display()
        ))
    })?;
    for (i, f) in frames.iter().enumerate() {
        f.validate(i as u64, n)
            .map_err(|m| Error::invalid(format!("refusing to write {}: {m}", path.display())))?;
    }
    io::write_atomic(path, schedule_to_jsonl(frames)?.as_bytes())
}

/// Reads and validates a schedule file for a rig of `n_lights` lights.
pub fn read_schedule(path: &Path, n_lights: usize) -> Result<Vec<Frame>> {
    parse_schedule(&io::read_to_string(path)?, path, n_lights)
}

/// Parses and validates schedule text; `path` is only used in messages, which
/// name the line (from 1) of the first thing wrong.
pub fn parse_schedule(text: &str, path: &Path, n_lights: usize) -> Result<Vec<Frame>> {
    if n_lights == 0 {
        return Err(Error::format(
            path,
            "cannot check a schedule against a rig with no lights",
        ));
    }
    let mut frames = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let at = i + 1;
        if line.trim().is_empty() {
            return Err(Error::format(
                path,
                format!("line {at}: empty line (one frame per line expected)"),
            ));
        }
        let frame: Frame = serde_json::from_str(line).map_err(|e| {
            let msg = e.to_string();
            let msg = msg.rfind(" at line ").map_or(msg.as_str(), |p| &msg[..p]);
            Error::format(
                path,
                format!("line {at}, column {}: not a valid frame: {msg}", e.column()),
            )
        })?;
        frame
            .validate(frames.len() as u64, n_lights)
            .map_err(|m| Error::format(path, format!("line {at}: {m}")))?;
        frames.push(frame);
    }
    if frames.is_empty() {
        return Err(Error::format(path, "the schedule has no frames"));
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::super::tests::fibonacci_rig;
    use super::super::{DEFAULT_BASE, DEFAULT_GROUP, angle_between};
    use super::*;
    use std::collections::HashSet;
    use std::path::PathBuf;

    fn table(n: usize) -> Neighbours {
        Neighbours::new(&fibonacci_rig(n)).unwrap()
    }

    fn temp_dir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("travatar-pattern-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// Angular radius of a spherical cap holding `k` of `n` evenly spread
    /// lights' share of the sphere: `2 pi (1 - cos r) = k 4 pi / n`.
    fn cap_radius(k: usize, n: usize) -> f64 {
        (1.0 - 2.0 * k as f64 / n as f64).acos()
    }

    #[test]
    fn pattern_schedule_group_frames_are_compact_groups() {
        for n in [50usize, 120, 356] {
            let rig = fibonacci_rig(n);
            let nb = Neighbours::new(&rig).unwrap();
            let dirs = rig.light_directions();
            let k = DEFAULT_GROUP;
            let base = DEFAULT_BASE;
            let frames = plan_schedule(&nb, PlanParams::new(2 * n)).unwrap();
            let bound = 2.0 * cap_radius(k, n);
            let (mut worst_rev, mut worst_pair, mut worst_ang) = (0, 0, 0.0f64);
            for f in &frames {
                assert_eq!(f.kind, FrameKind::Group);
                let c = f.centre.unwrap();
                let on: Vec<usize> = (0..n).filter(|&j| f.light[j] == 1.0).collect();
                assert_eq!(on.len(), k, "frame {}", f.frame);
                assert!(f.light.iter().all(|&v| v == 1.0 || v == base));
                let mut expected: Vec<usize> = nb
                    .nearest(c, k - 1)
                    .unwrap()
                    .iter()
                    .map(|&j| j as usize)
                    .collect();
                expected.push(c);
                expected.sort();
                assert_eq!(
                    on, expected,
                    "frame {}: the centre and its k-1 nearest",
                    f.frame
                );
                // No light outside the group is nearer to the centre than a member.
                let far = nb.nearest_angles(c, k - 1).unwrap()[k - 2];
                for j in (0..n).filter(|j| !on.contains(j)) {
                    assert!(angle_between(dirs[c], dirs[j]) >= far);
                }
                for &a in &on {
                    worst_rev = worst_rev.max(nb.rank(a, c).unwrap());
                    for &b in &on {
                        worst_pair = worst_pair.max(nb.rank(a, b).unwrap());
                        worst_ang = worst_ang.max(angle_between(dirs[a], dirs[b]));
                    }
                }
            }
            // Measured on these rigs: the centre is within each member's 8
            // nearest, but two members on opposite sides of the centre are
            // only ~20th neighbours of each other, so groups are *not* mutual
            // k-nearest sets. What holds: the reverse relation within 2(k-1),
            // and the group fits a cap of the area k lights cover.
            assert!(worst_rev <= 2 * (k - 1), "n {n}: reverse rank {worst_rev}");
            assert!(worst_pair <= 4 * k, "n {n}: pair rank {worst_pair}");
            assert!(
                worst_ang < bound,
                "n {n}: max pairwise angle {worst_ang} >= {bound}"
            );
        }
    }

    #[test]
    fn pattern_schedule_reproducible_by_seed() {
        let nb = table(60);
        let p = |seed| PlanParams {
            seed,
            ..PlanParams::new(150)
        };
        let a = plan_schedule(&nb, p(7)).unwrap();
        assert_eq!(a, plan_schedule(&nb, p(7)).unwrap());
        assert_eq!(
            schedule_to_jsonl(&a).unwrap(),
            schedule_to_jsonl(&plan_schedule(&nb, p(7)).unwrap()).unwrap()
        );
        let b = plan_schedule(&nb, p(8)).unwrap();
        assert_ne!(a, b);
        let ca: Vec<_> = a.iter().map(|f| f.centre).collect();
        let cb: Vec<_> = b.iter().map(|f| f.centre).collect();
        assert_ne!(ca, cb);
        // The first centres are not simply 0, 1, 2, ...
        assert_ne!(
            ca[..10].iter().map(|c| c.unwrap()).collect::<Vec<_>>(),
            (0..10).collect::<Vec<_>>()
        );
    }

    #[test]
    fn pattern_schedule_every_light_centre_once_per_cycle() {
        let n = 40;
        let nb = table(n);
        for seed in 0..5 {
            let frames = plan_schedule(
                &nb,
                PlanParams {
                    seed,
                    ..PlanParams::new(n * 5 + 13)
                },
            )
            .unwrap();
            let centres: Vec<usize> = frames.iter().map(|f| f.centre.unwrap()).collect();
            for cycle in centres.chunks(n) {
                let set: HashSet<_> = cycle.iter().collect();
                assert_eq!(
                    set.len(),
                    cycle.len(),
                    "seed {seed}: a centre repeats within a cycle"
                );
            }
            assert!(
                centres.windows(2).all(|w| w[0] != w[1]),
                "seed {seed}: same centre twice in a row"
            );
            for (i, f) in frames.iter().enumerate() {
                assert_eq!(f.frame, i as u64);
                assert_eq!(f.time, i as f64 / 20.0);
            }
        }
    }

    #[test]
    fn pattern_schedule_full_on_interleave() {
        let n = 30;
        let nb = table(n);
        let frames = plan_schedule(
            &nb,
            PlanParams {
                full_every: Some(3),
                ..PlanParams::new(3 * n + 1)
            },
        )
        .unwrap();
        let group_centres: Vec<usize> = frames.iter().filter_map(|f| f.centre).collect();
        for f in &frames {
            if f.frame % 3 == 0 {
                assert_eq!((f.kind, f.centre), (FrameKind::Full, None));
                assert!(f.light.iter().all(|&v| v == 1.0));
            } else {
                assert_eq!(f.kind, FrameKind::Group);
            }
        }
        assert_eq!(group_centres.len(), 2 * n);
        let first: HashSet<_> = group_centres[..n].iter().collect();
        assert_eq!(first.len(), n, "group frames cycle through every light");
        assert!(group_centres.windows(2).all(|w| w[0] != w[1]));
        for m in [0, 1] {
            let e = Planner::new(
                &nb,
                PlanParams {
                    full_every: Some(m),
                    ..PlanParams::new(10)
                },
            );
            assert!(e.is_err());
        }
    }

    #[test]
    fn pattern_schedule_parameter_errors() {
        let nb = table(5);
        let cases = [
            (PlanParams::new(0), "at least 1 frame"),
            (
                PlanParams {
                    group: 6,
                    ..PlanParams::new(10)
                },
                "larger than the rig's 5 lights",
            ),
            (
                PlanParams {
                    group: 0,
                    ..PlanParams::new(10)
                },
                "at least 1",
            ),
            (
                PlanParams {
                    group: 3,
                    base: 1.5,
                    ..PlanParams::new(10)
                },
                "base",
            ),
            (
                PlanParams {
                    group: 3,
                    base: -0.01,
                    ..PlanParams::new(10)
                },
                "base",
            ),
        ];
        for (p, want) in cases {
            let e = Planner::new(&nb, p).err().unwrap().to_string();
            assert!(e.contains(want), "{e:?} should contain {want:?}");
        }
        // k = n and a single-light rig are fine.
        assert_eq!(
            plan_schedule(
                &nb,
                PlanParams {
                    group: 5,
                    ..PlanParams::new(3)
                }
            )
            .unwrap()
            .len(),
            3
        );
        let one = Neighbours::from_directions(&[glam::DVec3::Y]).unwrap();
        let f = plan_schedule(
            &one,
            PlanParams {
                group: 1,
                ..PlanParams::new(3)
            },
        )
        .unwrap();
        assert!(
            f.iter()
                .all(|f| f.centre == Some(0) && f.light == vec![1.0])
        );
    }

    #[test]
    fn pattern_schedule_write_read_round_trip() {
        let nb = table(25);
        let frames = plan_schedule(
            &nb,
            PlanParams {
                full_every: Some(4),
                seed: 3,
                ..PlanParams::new(60)
            },
        )
        .unwrap();
        let mut frames = frames;
        // Append an OLAT and an environment frame by hand.
        let i = frames.len() as u64;
        frames.push(Frame::new(
            i,
            FrameKind::Olat,
            Some(4),
            super::super::olat(25, 4, 0.0).unwrap(),
        ));
        let env =
            super::super::env_pattern(&[0.3; 25], 25, super::super::EnvScale::Brightest).unwrap();
        frames.push(Frame::new(i + 1, FrameKind::Env, None, env.light));
        let dir = temp_dir("roundtrip");
        let path = dir.join("schedule.jsonl");
        write_schedule(&path, &frames).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), frames.len());
        assert!(
            text.lines()
                .next()
                .unwrap()
                .starts_with(r#"{"frame":0,"time":0.0,"kind":"full","light":[1.0,"#)
        );
        assert!(text.contains(r#""kind":"olat","centre":4,"#));
        assert_eq!(read_schedule(&path, 25).unwrap(), frames);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn pattern_schedule_reader_names_file_and_line() {
        let nb = table(4);
        let good = schedule_to_jsonl(
            &plan_schedule(
                &nb,
                PlanParams {
                    group: 2,
                    ..PlanParams::new(4)
                },
            )
            .unwrap(),
        )
        .unwrap();
        let lines: Vec<&str> = good.lines().collect();
        let with_line3 = |l: &str| [lines[0], lines[1], l, lines[3]].join("\n");
        let g = r#""kind":"group","centre":1"#;
        let cases = [
            (with_line3("{not json"), "line 3, column"),
            (
                with_line3(r#"{"frame":2,"time":0.1,"kind":"group","centre":1}"#),
                "line 3, column",
            ),
            (
                with_line3(&format!(
                    r#"{{"frame":2,"time":0.1,{g},"light":[1,1,0.05]}}"#
                )),
                "line 3: frame 2: light has 3 intensities, the rig has 4 lights",
            ),
            (
                with_line3(&format!(
                    r#"{{"frame":2,"time":0.1,{g},"light":[1,1,-0.05,0.05]}}"#
                )),
                "line 3: frame 2: light 2 has intensity -0.05",
            ),
            (
                with_line3(&format!(
                    r#"{{"frame":2,"time":0.1,{g},"light":[1,1,1.5,0.05]}}"#
                )),
                "above 1.0",
            ),
            (
                with_line3(&format!(
                    r#"{{"frame":5,"time":0.25,{g},"light":[1,1,0.05,0.05]}}"#
                )),
                "line 3: frame number 5 where 2 was expected",
            ),
            (
                with_line3(&format!(
                    r#"{{"frame":2,"time":0.2,{g},"light":[1,1,0.05,0.05]}}"#
                )),
                "line 3: frame 2: time 0.2 s does not match",
            ),
            (
                with_line3(r#"{"frame":2,"time":0.1,"kind":"group","light":[1,1,0.05,0.05]}"#),
                "line 3: frame 2: kind \"group\" needs a \"centre\"",
            ),
            (
                with_line3(r#"{"frame":2,"time":0.1,"kind":"olat","centre":9,"light":[1,0,0,0]}"#),
                "centre light 9 is out of range",
            ),
            (
                with_line3(r#"{"frame":2,"time":0.1,"kind":"olat","centre":1,"light":[1,0,0,0]}"#),
                "centre light 1 of a \"olat\" frame is at 0",
            ),
            (
                with_line3(r#"{"frame":2,"time":0.1,"kind":"full","centre":1,"light":[1,1,1,1]}"#),
                "kind \"full\" has no centre",
            ),
            (
                with_line3(r#"{"frame":2,"time":0.1,"kind":"full","light":[1,1,0.5,1]}"#),
                "full-on frame has light 2 at 0.5",
            ),
            (
                with_line3(r#"{"frame":2,"time":0.1,"kind":"strobe","light":[1,1,1,1]}"#),
                "line 3, column",
            ),
            (with_line3(""), "line 3: empty line"),
            (String::new(), "no frames"),
        ];
        for (text, want) in cases {
            let e = parse_schedule(&text, Path::new("dir/plan.jsonl"), 4)
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("dir/plan.jsonl: "), "{e}");
            assert!(e.contains(want), "{e:?} should contain {want:?}");
        }
        assert_eq!(parse_schedule(&good, Path::new("p"), 4).unwrap().len(), 4);
        // Windows line ends are fine; a missing file is named.
        assert_eq!(
            parse_schedule(&good.replace('\n', "\r\n"), Path::new("p"), 4)
                .unwrap()
                .len(),
            4
        );
        let e = read_schedule(Path::new("/nonexistent/plan.jsonl"), 4)
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/plan.jsonl"), "{e}");
        assert!(parse_schedule(&good, Path::new("p"), 0).is_err());
    }

    #[test]
    fn pattern_schedule_write_refuses_invalid() {
        let dir = temp_dir("refuse");
        let path = dir.join("bad.jsonl");
        assert!(
            write_schedule(&path, &[])
                .unwrap_err()
                .to_string()
                .contains("no frames")
        );
        let bad = [Frame::new(0, FrameKind::Env, None, vec![2.0, 0.0])];
        let e = write_schedule(&path, &bad).unwrap_err().to_string();
        assert!(e.contains("refusing") && e.contains("light 0"), "{e}");
        assert!(!path.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn pattern_schedule_bounded_draw_is_uniform_enough() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut counts = [0usize; 7];
        for _ in 0..70_000 {
            counts[below(&mut rng, 7) as usize] += 1;
        }
        assert!(
            counts.iter().all(|&c| (9_500..10_500).contains(&c)),
            "{counts:?}"
        );
        assert_eq!(below(&mut rng, 1), 0);
    }
}
