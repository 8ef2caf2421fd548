//! Light patterns, as a light stage plays them.
//!
//! A pattern is a light vector: one non-negative linear intensity per rig
//! light, in rig order, where 1.0 is one unit at full brightness (a unit
//! cannot go brighter, so every pattern here lies in `[0, 1]`).
//!
//! - [`group`]: a centre light and its `k - 1` nearest neighbours (by angle
//!   between light directions from the stage centre) at 1.0, every other light
//!   at a known base level (TRAvatar section 3.2: seven adjacent lights at full
//!   power, the rest at a low known brightness; defaults [`DEFAULT_GROUP`] and
//!   [`DEFAULT_BASE`]).
//! - [`olat`]: one light at 1.0, the others at 0 (or at a base level).
//! - [`full_on`]: every light at 1.0.
//! - [`env_pattern`]: what the stage plays to reproduce an environment map's
//!   light vector, scaled and clipped to the units' full brightness.
//!
//! Neighbours come from a [`Neighbours`] table built once per rig. Capture
//! schedules (sequences of frames, JSON Lines on disk) are in [`schedule`].

pub mod schedule;

pub use schedule::{
    CAPTURE_FPS, Frame, FrameKind, MAX_FRAMES, MAX_SCHEDULE_VALUES, PlanParams, Planner,
    frame_time, parse_schedule, plan_schedule, read_schedule, schedule_to_jsonl, write_schedule,
};

use crate::rig::Rig;
use crate::{Error, Result};
use glam::DVec3;

/// Lights per group-light frame in the paper (a centre and six neighbours).
pub const DEFAULT_GROUP: usize = 7;

/// Intensity of the lights outside the group in a group-light frame.
pub const DEFAULT_BASE: f32 = 0.05;

/// Most lights a rig may have for light patterns ([`Neighbours`],
/// `travatar-capture plan`): eight times the project's 356-light stage. The
/// neighbour table holds `n (n - 1)` entries (about 200 MB at this limit), so
/// larger rigs are refused with this limit in the message.
pub const MAX_LIGHTS: usize = 4096;

/// For every light, the other lights ordered by angle from it (nearest first).
///
/// Angles are between the unit directions from the stage centre to the lights
/// ([`Rig::light_directions`]); ties are broken by the lower light index, so
/// the table is deterministic. Built once per rig in `O(n^2 log n)` and holding
/// `n (n - 1)` indices (0.5 MB for the 356-light stage).
#[derive(Clone, Debug)]
pub struct Neighbours {
    n: usize,
    /// Row `i` (length `n - 1`) lists the lights other than `i`, nearest first.
    order: Vec<u32>,
    /// Angle in radians matching each entry of `order`.
    angle: Vec<f64>,
}

/// Angle in radians between two unit vectors, accurate also for small angles.
pub fn angle_between(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b))
}

impl Neighbours {
    /// The table of a rig's lights.
    pub fn new(rig: &Rig) -> Result<Neighbours> {
        Neighbours::from_directions(&rig.light_directions())
    }

    /// The table of lights with the given directions (rig order). They need
    /// not be unit length but must be finite and non-zero; at most
    /// [`MAX_LIGHTS`] of them.
    pub fn from_directions(directions: &[DVec3]) -> Result<Neighbours> {
        let n = directions.len();
        if n == 0 {
            return Err(Error::invalid(
                "light patterns need a rig with at least one light, the rig has none",
            ));
        }
        if n > MAX_LIGHTS {
            return Err(Error::invalid(format!(
                "the rig has {n} lights, more than the {MAX_LIGHTS} a neighbour table is built for"
            )));
        }
        let mut dirs = Vec::with_capacity(n);
        for (i, d) in directions.iter().enumerate() {
            let u = d.normalize_or_zero();
            if !d.is_finite() || u == DVec3::ZERO {
                return Err(Error::invalid(format!(
                    "light {i}: direction {d} is not a finite non-zero vector"
                )));
            }
            dirs.push(u);
        }
        let mut order = Vec::with_capacity(n * (n - 1));
        let mut angle = Vec::with_capacity(n * (n - 1));
        let mut row: Vec<(f64, u32)> = Vec::with_capacity(n.saturating_sub(1));
        for (i, &a) in dirs.iter().enumerate() {
            row.clear();
            row.extend(
                dirs.iter()
                    .enumerate()
                    .filter(|&(j, _)| j != i)
                    .map(|(j, &b)| (angle_between(a, b), j as u32)),
            );
            row.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
            order.extend(row.iter().map(|&(_, j)| j));
            angle.extend(row.iter().map(|&(t, _)| t));
        }
        Ok(Neighbours { n, order, angle })
    }

    /// Number of lights of the rig.
    pub fn n_lights(&self) -> usize {
        self.n
    }

    fn check_light(&self, light: usize) -> Result<()> {
        if light >= self.n {
            return Err(Error::invalid(format!(
                "light index {light} is out of range: the rig has {} lights (0..={})",
                self.n,
                self.n - 1
            )));
        }
        Ok(())
    }

    /// The `m` lights nearest to `light` (excluding it), nearest first.
    pub fn nearest(&self, light: usize, m: usize) -> Result<&[u32]> {
        self.check_light(light)?;
        if m > self.n - 1 {
            return Err(Error::invalid(format!(
                "light {light} has only {} other lights, {m} nearest neighbours were asked for",
                self.n - 1
            )));
        }
        let row = light * (self.n - 1);
        Ok(&self.order[row..row + m])
    }

    /// The angles (radians) from `light` to its `m` nearest lights, in the
    /// order of [`Neighbours::nearest`].
    pub fn nearest_angles(&self, light: usize, m: usize) -> Result<&[f64]> {
        self.nearest(light, m)?;
        let row = light * (self.n - 1);
        Ok(&self.angle[row..row + m])
    }

    /// Rank of `other` among the neighbours of `light`: 1 for the nearest,
    /// `n - 1` for the farthest; 0 when `other == light`.
    pub fn rank(&self, light: usize, other: usize) -> Result<usize> {
        self.check_light(light)?;
        self.check_light(other)?;
        if light == other {
            return Ok(0);
        }
        let row = &self.order[light * (self.n - 1)..(light + 1) * (self.n - 1)];
        Ok(row
            .iter()
            .position(|&j| j as usize == other)
            .map_or(0, |p| p + 1))
    }

    /// The lights of the group of size `k` around `centre`: the centre first,
    /// then its `k - 1` nearest neighbours, nearest first.
    pub fn group_members(&self, centre: usize, k: usize) -> Result<Vec<usize>> {
        check_group_size(k, self.n)?;
        let mut members = Vec::with_capacity(k);
        members.push(centre);
        members.extend(self.nearest(centre, k - 1)?.iter().map(|&j| j as usize));
        Ok(members)
    }
}

/// Checks a group size `k` for a rig of `n_lights` lights.
pub fn check_group_size(k: usize, n_lights: usize) -> Result<()> {
    if n_lights == 0 {
        return Err(Error::invalid(
            "light patterns need a rig with at least one light, the rig has none",
        ));
    }
    if k == 0 {
        return Err(Error::invalid("group size must be at least 1 light, got 0"));
    }
    if k > n_lights {
        return Err(Error::invalid(format!(
            "group size {k} is larger than the rig's {n_lights} lights"
        )));
    }
    Ok(())
}

/// Checks a base level: a finite intensity in `[0, 1]`.
pub fn check_base(base: f32) -> Result<()> {
    if !(0.0..=1.0).contains(&base) {
        return Err(Error::invalid(format!(
            "base level must be an intensity in [0, 1] (1 = a unit at full brightness), got {base}"
        )));
    }
    Ok(())
}

/// A group-light pattern: the `k` lights of [`Neighbours::group_members`] at
/// 1.0, every other light at `base`.
pub fn group(neighbours: &Neighbours, centre: usize, k: usize, base: f32) -> Result<Vec<f32>> {
    check_base(base)?;
    let mut light = vec![base; neighbours.n_lights()];
    for j in neighbours.group_members(centre, k)? {
        light[j] = 1.0;
    }
    Ok(light)
}

/// A one-light-at-a-time pattern: `light` at 1.0, the others at `base`
/// (0.0 for a classic OLAT frame).
pub fn olat(n_lights: usize, light: usize, base: f32) -> Result<Vec<f32>> {
    check_base(base)?;
    if n_lights == 0 {
        return Err(Error::invalid(
            "light patterns need a rig with at least one light, the rig has none",
        ));
    }
    if light >= n_lights {
        return Err(Error::invalid(format!(
            "light index {light} is out of range: the rig has {n_lights} lights"
        )));
    }
    let mut l = vec![base; n_lights];
    l[light] = 1.0;
    Ok(l)
}

/// Every light at full brightness.
pub fn full_on(n_lights: usize) -> Result<Vec<f32>> {
    if n_lights == 0 {
        return Err(Error::invalid(
            "light patterns need a rig with at least one light, the rig has none",
        ));
    }
    Ok(vec![1.0; n_lights])
}

/// How an environment light vector is scaled to unit intensities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EnvScale {
    /// The brightest light plays at exactly 1.0; nothing is clipped.
    Brightest,
    /// Multiply by this factor (finite, > 0), then clip each light to 1.0.
    Fixed(f32),
}

/// A stage pattern reproducing an environment map, and how it was made.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvPattern {
    /// Intensities in rig order, each `min(1, scale * radiance)`.
    pub light: Vec<f32>,
    /// The factor from the input radiance to unit intensity: a frame
    /// captured with this pattern shows the environment at `scale` times
    /// its radiance (divide by `scale` to compare with a render).
    pub scale: f32,
    /// How many lights were clipped to 1.0 (their `scale * radiance` > 1):
    /// the stage could not reproduce them.
    pub clipped: usize,
}

/// The pattern that reproduces an environment light vector on the stage.
///
/// `radiance` is a linear light vector (per light, rig order, any scale), as
/// the environment-map code computes it; it must have `n_lights` entries, each
/// finite and non-negative. An all-black input with [`EnvScale::Brightest`]
/// gives an all-zero pattern with `scale` 1.0.
pub fn env_pattern(radiance: &[f32], n_lights: usize, scale: EnvScale) -> Result<EnvPattern> {
    if radiance.len() != n_lights {
        return Err(Error::invalid(format!(
            "environment light vector has {} entries, the rig has {n_lights} lights",
            radiance.len()
        )));
    }
    if n_lights == 0 {
        return Err(Error::invalid(
            "light patterns need a rig with at least one light, the rig has none",
        ));
    }
    for (i, &r) in radiance.iter().enumerate() {
        if !r.is_finite() || r < 0.0 {
            return Err(Error::invalid(format!(
                "environment light vector: light {i} has radiance {r}, expected a finite value >= 0"
            )));
        }
    }
    let scale = match scale {
        EnvScale::Brightest => {
            let max = radiance.iter().fold(0.0f32, |m, &r| m.max(r));
            if max == 0.0 {
                return Ok(EnvPattern {
                    light: radiance.to_vec(),
                    scale: 1.0,
                    clipped: 0,
                });
            }
            // Divide rather than multiply by 1/max, so that the brightest
            // light is exactly 1.0 and no light rounds above it.
            let light = radiance.iter().map(|&r| r / max).collect();
            return Ok(EnvPattern {
                light,
                scale: 1.0 / max,
                clipped: 0,
            });
        }
        EnvScale::Fixed(s) if s.is_finite() && s > 0.0 => s,
        EnvScale::Fixed(s) => {
            return Err(Error::invalid(format!(
                "environment pattern scale must be finite and > 0, got {s}"
            )));
        }
    };
    let mut clipped = 0;
    let light = radiance
        .iter()
        .map(|&r| {
            let v = r * scale;
            if v > 1.0 {
                clipped += 1;
                1.0
            } else {
                v
            }
        })
        .collect();
    Ok(EnvPattern {
        light,
        scale,
        clipped,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::rig::Light;

    /// `n` lights on a Fibonacci sphere of radius 1800 mm (the paper's 3.6 m stage).
    pub(crate) fn fibonacci_rig(n: usize) -> Rig {
        let lights = crate::rig::stage::fibonacci_sphere(n)
            .into_iter()
            .enumerate()
            .map(|(i, d)| Light {
                id: i as u32,
                position: (d * 1800.0).to_array(),
            })
            .collect();
        Rig {
            version: 1,
            units: "mm".into(),
            lights,
            cameras: vec![],
        }
    }

    fn table(n: usize) -> Neighbours {
        Neighbours::new(&fibonacci_rig(n)).unwrap()
    }

    #[test]
    fn neighbours_sorted_and_exclude_self() {
        let nb = table(50);
        for i in 0..50 {
            let near = nb.nearest(i, 49).unwrap();
            assert!(!near.contains(&(i as u32)));
            let ang = nb.nearest_angles(i, 49).unwrap();
            assert!(ang.windows(2).all(|w| w[0] <= w[1]));
            let dirs = fibonacci_rig(50).light_directions();
            for (&j, &a) in near.iter().zip(ang) {
                assert!((angle_between(dirs[i], dirs[j as usize]) - a).abs() < 1e-12);
            }
            assert_eq!(nb.rank(i, near[0] as usize).unwrap(), 1);
            assert_eq!(nb.rank(i, i).unwrap(), 0);
        }
        assert!(nb.nearest(0, 50).is_err());
        assert!(nb.nearest(50, 1).is_err());
    }

    #[test]
    fn neighbours_tie_break_by_index() {
        // Four lights on the equator, 90 degrees apart: 1 and 3 tie for 0.
        let d = [DVec3::X, DVec3::Z, -DVec3::X, -DVec3::Z];
        let nb = Neighbours::from_directions(&d).unwrap();
        assert_eq!(nb.nearest(0, 3).unwrap(), &[1, 3, 2]);
        assert_eq!(nb.nearest(2, 3).unwrap(), &[1, 3, 0]);
    }

    #[test]
    fn pattern_errors_instead_of_panics() {
        assert!(
            Neighbours::from_directions(&[])
                .unwrap_err()
                .to_string()
                .contains("no")
        );
        let e = Neighbours::from_directions(&[DVec3::X, DVec3::ZERO]).unwrap_err();
        assert!(e.to_string().contains("light 1"), "{e}");
        let nb = table(10);
        let e = group(&nb, 0, 11, 0.05).unwrap_err().to_string();
        assert!(e.contains("11") && e.contains("10 lights"), "{e}");
        assert!(
            group(&nb, 0, 0, 0.05)
                .unwrap_err()
                .to_string()
                .contains("at least 1")
        );
        for b in [-0.1, 1.5, f32::NAN] {
            assert!(
                group(&nb, 0, 7, b)
                    .unwrap_err()
                    .to_string()
                    .contains("base")
            );
            assert!(olat(10, 0, b).is_err());
        }
        assert!(
            group(&nb, 10, 7, 0.05)
                .unwrap_err()
                .to_string()
                .contains("out of range")
        );
        assert!(olat(10, 10, 0.0).is_err());
        assert!(olat(0, 0, 0.0).is_err());
        assert!(full_on(0).is_err());
        // k = n: every light in the group.
        assert!(group(&nb, 3, 10, 0.05).unwrap().iter().all(|&v| v == 1.0));
    }

    #[test]
    fn pattern_group_olat_full() {
        let nb = table(100);
        let g = group(&nb, 42, 7, 0.05).unwrap();
        assert_eq!(g.len(), 100);
        assert_eq!(g.iter().filter(|&&v| v == 1.0).count(), 7);
        assert_eq!(g.iter().filter(|&&v| v == 0.05).count(), 93);
        assert_eq!(g[42], 1.0);
        for &j in nb.nearest(42, 6).unwrap() {
            assert_eq!(g[j as usize], 1.0);
        }
        let o = olat(100, 5, 0.0).unwrap();
        assert_eq!(o.iter().sum::<f32>(), 1.0);
        assert_eq!(o[5], 1.0);
        let o = olat(100, 5, 0.05).unwrap();
        assert_eq!(o.iter().filter(|&&v| v == 0.05).count(), 99);
        assert_eq!(full_on(100).unwrap(), vec![1.0; 100]);
    }

    #[test]
    fn pattern_env_brightest_scale() {
        let r = [0.5, 2.0, 0.0, 1.0];
        let p = env_pattern(&r, 4, EnvScale::Brightest).unwrap();
        assert_eq!(p.scale, 0.5);
        assert_eq!(p.light, vec![0.25, 1.0, 0.0, 0.5]);
        assert_eq!(p.clipped, 0);
        // An awkward maximum still lands exactly on 1.0.
        let r = [0.3, 7.1, 3.3];
        let p = env_pattern(&r, 3, EnvScale::Brightest).unwrap();
        assert_eq!(p.light[1], 1.0);
        assert!(p.light.iter().all(|&v| (0.0..=1.0).contains(&v)));
        let p = env_pattern(&[0.0; 3], 3, EnvScale::Brightest).unwrap();
        assert_eq!((p.light, p.scale, p.clipped), (vec![0.0; 3], 1.0, 0));
    }

    #[test]
    fn pattern_env_fixed_scale_clips() {
        let r = [0.5, 2.0, 0.0, 1.0, 0.25];
        let p = env_pattern(&r, 5, EnvScale::Fixed(2.0)).unwrap();
        assert_eq!(p.scale, 2.0);
        assert_eq!(p.light, vec![1.0, 1.0, 0.0, 1.0, 0.5]);
        // 0.5 * 2 = 1.0 exactly is not clipped; 2.0 and 1.0 are.
        assert_eq!(p.clipped, 2);
        for s in [0.0, -1.0, f32::INFINITY, f32::NAN] {
            let e = env_pattern(&r, 5, EnvScale::Fixed(s))
                .unwrap_err()
                .to_string();
            assert!(e.contains("scale"), "{e}");
        }
    }

    #[test]
    fn pattern_env_rejects_bad_input_naming_light() {
        for bad in [-0.5, f32::NAN, f32::INFINITY] {
            let e = env_pattern(&[0.1, 0.2, bad, 0.3], 4, EnvScale::Brightest)
                .unwrap_err()
                .to_string();
            assert!(e.contains("light 2"), "{e}");
        }
        let e = env_pattern(&[0.1, 0.2], 3, EnvScale::Brightest)
            .unwrap_err()
            .to_string();
        assert!(e.contains("2 entries") && e.contains("3 lights"), "{e}");
        assert!(env_pattern(&[], 0, EnvScale::Brightest).is_err());
    }
}
