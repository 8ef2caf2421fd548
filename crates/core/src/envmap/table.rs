//! The pixel-to-cell table: which light's cell each pixel of a lat-long map
//! belongs to, stored as runs along rows, and the conversion of a map to the
//! light vector in one pass over its pixels.

use super::direction::{direction_pixel, pixel_direction, rotate_about_y, row_solid_angle};
use super::{EnvMap, LightVector};
use crate::{Error, Result};
use glam::DVec3;
use rayon::prelude::*;

/// How cells are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum CellMode {
    /// Spherical Voronoi cells: each direction belongs to the light nearest to
    /// it by angle. The default.
    #[default]
    Sphere,
    /// The paper's literal variant: a planar Voronoi diagram of the lights'
    /// positions projected into the lat-long image (no wrap-around at the
    /// seam), built with a Delaunay triangulation (spade).
    Equirect,
}

/// A run of consecutive pixels of one row that belong to one light's cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Run {
    start: u32,
    end: u32,
    light: u32,
}

/// A light whose cell holds no pixel centre of the map (the map is too small
/// for the rig). Its value is taken from the single pixel that contains the
/// light's direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EmptyCell {
    /// The light's index in rig order.
    pub light: usize,
    /// The pixel `(i, j)` whose radiance the light takes instead.
    pub pixel: (usize, usize),
}

/// Which light's cell each pixel belongs to, for one map size, one rig, one
/// rotation and one [`CellMode`]. Build once, convert many maps.
#[derive(Clone, Debug)]
pub struct CellTable {
    width: usize,
    height: usize,
    n_lights: usize,
    mode: CellMode,
    /// Unit light directions as placed on the map (rotation applied).
    lights: Vec<DVec3>,
    /// Runs of all rows; row `j` is `runs[row_start[j]..row_start[j + 1]]`.
    runs: Vec<Run>,
    row_start: Vec<usize>,
    /// Solid angle (sr) of each light's cell, as covered by pixels.
    solid_angle: Vec<f64>,
    empty: Vec<EmptyCell>,
}

impl CellTable {
    /// Builds the table for `width x height` maps and the lights at unit
    /// `directions` (rig order), with the map turned by `rotate_deg` about +y
    /// (equivalently, the lights turned by `-rotate_deg`). Refuses more than
    /// [`super::MAX_LIGHTS`] lights and maps larger than
    /// [`super::MAX_MAP_WIDTH`] x [`super::MAX_MAP_HEIGHT`].
    pub fn build(
        directions: &[DVec3],
        width: usize,
        height: usize,
        mode: CellMode,
        rotate_deg: f64,
    ) -> Result<CellTable> {
        if directions.is_empty() {
            return Err(Error::invalid(
                "cannot build a cell table for a rig with no lights",
            ));
        }
        if width == 0 || height == 0 {
            return Err(Error::invalid(format!(
                "environment map size {width}x{height} has no pixels"
            )));
        }
        if directions.len() > super::MAX_LIGHTS {
            return Err(Error::invalid(format!(
                "the rig has {} lights, more than the {} a cell table is built for",
                directions.len(),
                super::MAX_LIGHTS
            )));
        }
        if width > super::MAX_MAP_WIDTH || height > super::MAX_MAP_HEIGHT {
            return Err(Error::invalid(format!(
                "environment map size {width}x{height} is larger than the limit of {}x{}",
                super::MAX_MAP_WIDTH,
                super::MAX_MAP_HEIGHT
            )));
        }
        if !rotate_deg.is_finite() {
            return Err(Error::invalid(format!(
                "rotation {rotate_deg} is not a finite angle"
            )));
        }
        let lights: Vec<DVec3> = directions
            .iter()
            .enumerate()
            .map(|(k, d)| {
                let len = d.length();
                if !len.is_finite() || len < 1e-12 {
                    Err(Error::invalid(format!(
                        "light {k} has no direction ({d:?})"
                    )))
                } else {
                    Ok(rotate_about_y(*d / len, -rotate_deg))
                }
            })
            .collect::<Result<_>>()?;
        let labels = match mode {
            CellMode::Sphere => sphere_labels(&lights, width, height),
            CellMode::Equirect => super::equirect::labels(&lights, width, height)?,
        };
        Ok(Self::from_labels(&lights, &labels, width, height, mode))
    }

    fn from_labels(
        lights: &[DVec3],
        labels: &[u32],
        width: usize,
        height: usize,
        mode: CellMode,
    ) -> CellTable {
        let n = lights.len();
        let mut runs = Vec::new();
        let mut row_start = Vec::with_capacity(height + 1);
        let mut solid_angle = vec![0.0f64; n];
        for j in 0..height {
            row_start.push(runs.len());
            let row = &labels[j * width..(j + 1) * width];
            let w = row_solid_angle(j, width, height);
            let mut start = 0;
            for i in 1..=width {
                if i == width || row[i] != row[start] {
                    let light = row[start];
                    runs.push(Run {
                        start: start as u32,
                        end: i as u32,
                        light,
                    });
                    solid_angle[light as usize] += w * (i - start) as f64;
                    start = i;
                }
            }
        }
        row_start.push(runs.len());
        let empty = (0..n)
            .filter(|&k| solid_angle[k] == 0.0)
            .map(|k| EmptyCell {
                light: k,
                pixel: direction_pixel(lights[k], width, height),
            })
            .collect();
        CellTable {
            width,
            height,
            n_lights: n,
            mode,
            lights: lights.to_vec(),
            runs,
            row_start,
            solid_angle,
            empty,
        }
    }

    /// Map width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Map height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Number of lights.
    pub fn n_lights(&self) -> usize {
        self.n_lights
    }

    /// The mode the cells were drawn in.
    pub fn mode(&self) -> CellMode {
        self.mode
    }

    /// Unit light directions as placed on the map: the rig's directions turned
    /// by minus the rotation.
    pub fn light_directions(&self) -> &[DVec3] {
        &self.lights
    }

    /// Solid angle (steradians) that each light's cell covers on the map;
    /// zero for the lights listed by [`CellTable::empty_cells`].
    pub fn solid_angles(&self) -> &[f64] {
        &self.solid_angle
    }

    /// Lights whose cells hold no pixel centre: the map is too small for the
    /// rig. Each takes the radiance of the pixel containing its direction.
    pub fn empty_cells(&self) -> &[EmptyCell] {
        &self.empty
    }

    /// The light whose cell holds pixel `(i, j)`.
    pub fn cell_of(&self, i: usize, j: usize) -> usize {
        let row = &self.runs[self.row_start[j]..self.row_start[j + 1]];
        let k = row.partition_point(|r| r.end as usize <= i);
        row[k].light as usize
    }

    /// The light vector of `map`: per light and channel, the solid-angle
    /// weighted mean radiance of its cell, times `2^exposure_ev`. Sums are
    /// taken in `f64`; a result that does not fit a finite `f32` (a map of
    /// huge radiance, a large exposure) is an error naming the light, the
    /// channel and the value, never an infinite intensity.
    pub fn convert(&self, map: &EnvMap, exposure_ev: f64) -> Result<LightVector> {
        if map.width != self.width || map.height != self.height {
            return Err(Error::invalid(format!(
                "environment map is {}x{} but the cell table was built for {}x{}",
                map.width, map.height, self.width, self.height
            )));
        }
        if !exposure_ev.is_finite() {
            return Err(Error::invalid(format!(
                "exposure {exposure_ev} EV is not finite"
            )));
        }
        let mut acc = vec![[0.0f64; 3]; self.n_lights];
        let row_len = 3 * self.width;
        for (j, row) in map.rgb.chunks_exact(row_len).enumerate() {
            let w = row_solid_angle(j, self.width, self.height);
            for run in &self.runs[self.row_start[j]..self.row_start[j + 1]] {
                let s = sum_rgb(&row[3 * run.start as usize..3 * run.end as usize]);
                let a = &mut acc[run.light as usize];
                a[0] += w * s[0];
                a[1] += w * s[1];
                a[2] += w * s[2];
            }
        }
        let gain = exposure_ev.exp2();
        let mut out = LightVector {
            r: vec![0.0; self.n_lights],
            g: vec![0.0; self.n_lights],
            b: vec![0.0; self.n_lights],
        };
        let to_f32 = |k: usize, c: usize, v: f64| -> Result<f32> {
            let x = v as f32;
            if x.is_finite() {
                Ok(x)
            } else {
                Err(Error::invalid(format!(
                    "light {k}, channel {}: intensity {v:e} (cell mean radiance times 2^{exposure_ev} EV) \
                     overflows a 32-bit float (largest {:e}); lower the exposure or scale the map",
                    ["R", "G", "B"][c],
                    f32::MAX
                )))
            }
        };
        for (k, acc) in acc.iter().enumerate() {
            let (mean, scale) = if self.solid_angle[k] > 0.0 {
                (*acc, gain / self.solid_angle[k])
            } else {
                let cell = self
                    .empty
                    .iter()
                    .find(|e| e.light == k)
                    .expect("empty cells are listed");
                let p = 3 * (cell.pixel.1 * self.width + cell.pixel.0);
                (
                    [
                        map.rgb[p] as f64,
                        map.rgb[p + 1] as f64,
                        map.rgb[p + 2] as f64,
                    ],
                    gain,
                )
            };
            out.r[k] = to_f32(k, 0, mean[0] * scale)?;
            out.g[k] = to_f32(k, 1, mean[1] * scale)?;
            out.b[k] = to_f32(k, 2, mean[2] * scale)?;
        }
        Ok(out)
    }
}

/// Sum of the red, green and blue samples of interleaved RGB pixels, in
/// `f64` (a row of samples near `f32::MAX` must not overflow). Four pixels
/// (12 floats) at a time so that the compiler vectorises it.
fn sum_rgb(px: &[f32]) -> [f64; 3] {
    let mut lanes = [0.0f64; 12];
    let chunks = px.chunks_exact(12);
    let rest = chunks.remainder();
    for c in chunks {
        for (l, v) in lanes.iter_mut().zip(c) {
            *l += *v as f64;
        }
    }
    let mut s = [0.0f64; 3];
    for (k, l) in lanes.iter().enumerate() {
        s[k % 3] += *l;
    }
    for (k, v) in rest.iter().enumerate() {
        s[k % 3] += *v as f64;
    }
    s
}

/// Nearest light by angle for every pixel centre. Exact, and fast: pixels are
/// taken in tiles; a tile whose directions lie within angle `r` of its centre
/// direction `c` can only have nearest lights within `d(c) + 2r` of `c`, where
/// `d(c)` is the angle from `c` to its own nearest light, so each pixel is
/// compared with that short candidate list only. Ties go to the lower index.
fn sphere_labels(lights: &[DVec3], width: usize, height: usize) -> Vec<u32> {
    const TILE: usize = 16;
    let mut labels = vec![0u32; width * height];
    labels
        .par_chunks_mut(width * TILE)
        .enumerate()
        .for_each(|(tj, band)| {
            let j0 = tj * TILE;
            let rows = band.len() / width;
            let mut candidates = Vec::new();
            for i0 in (0..width).step_by(TILE) {
                let cols = TILE.min(width - i0);
                let dirs = |f: &mut dyn FnMut(usize, usize, DVec3)| {
                    for dj in 0..rows {
                        for di in 0..cols {
                            f(di, dj, pixel_direction(i0 + di, j0 + dj, width, height));
                        }
                    }
                };
                let mut sum = DVec3::ZERO;
                dirs(&mut |_, _, d| sum += d);
                let c = if sum.length() > 1e-9 {
                    sum.normalize()
                } else {
                    pixel_direction(i0, j0, width, height)
                };
                let mut cos_r = 1.0f64;
                dirs(&mut |_, _, d| cos_r = cos_r.min(d.dot(c)));
                let r = cos_r.clamp(-1.0, 1.0).acos();
                let d_near = lights
                    .iter()
                    .map(|l| l.dot(c))
                    .fold(-1.0f64, f64::max)
                    .clamp(-1.0, 1.0)
                    .acos();
                let reach = d_near + 2.0 * r + 1e-9;
                candidates.clear();
                if reach >= std::f64::consts::PI {
                    candidates.extend(0..lights.len() as u32);
                } else {
                    let cos_reach = reach.cos();
                    candidates.extend(
                        (0..lights.len() as u32)
                            .filter(|&k| lights[k as usize].dot(c) >= cos_reach),
                    );
                }
                dirs(&mut |di, dj, d| {
                    let mut best = candidates[0];
                    let mut best_dot = f64::NEG_INFINITY;
                    for &k in &candidates {
                        let dot = lights[k as usize].dot(d);
                        if dot > best_dot {
                            best_dot = dot;
                            best = k;
                        }
                    }
                    band[dj * width + i0 + di] = best;
                });
            }
        });
    labels
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_match_brute_force() {
        let lights = crate::rig::stage::fibonacci_sphere(97);
        let (w, h) = (101, 47);
        let t = CellTable::build(&lights, w, h, CellMode::Sphere, 0.0).unwrap();
        for j in 0..h {
            for i in 0..w {
                let d = pixel_direction(i, j, w, h);
                let mut best = 0;
                for k in 0..lights.len() {
                    if lights[k].dot(d) > lights[best].dot(d) {
                        best = k;
                    }
                }
                assert_eq!(t.cell_of(i, j), best, "pixel {i},{j}");
            }
        }
    }

    #[test]
    fn cells_cover_the_sphere() {
        let t = CellTable::build(
            &crate::rig::stage::fibonacci_sphere(356),
            256,
            128,
            CellMode::Sphere,
            0.0,
        )
        .unwrap();
        let total: f64 = t.solid_angles().iter().sum();
        assert!((total - 4.0 * std::f64::consts::PI).abs() < 1e-2, "{total}");
        assert!(t.empty_cells().is_empty());
    }

    #[test]
    fn sum_rgb_matches_naive() {
        let px: Vec<f32> = (0..3 * 23).map(|k| k as f32 * 0.5).collect();
        let s = sum_rgb(&px);
        for (c, sum) in s.iter().enumerate() {
            let naive: f32 = px.iter().skip(c).step_by(3).sum();
            assert!((sum - naive as f64).abs() < 1e-3);
        }
    }
}
