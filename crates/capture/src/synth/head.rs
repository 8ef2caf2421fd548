//! The procedural subject: a closed head-and-neck bust with a UV chart.
//!
//! The surface is a grid of `rings x segments` quads over `(u, v)`: `u` runs
//! around the vertical axis (`u = 0.5` faces `+z`, the seam is at the back)
//! and `v` from the crown (`v = 0`) down the face and the neck to the centre
//! of the flat bottom cap (`v = 1`). A base shape (a cranium ellipsoid
//! flowing into an elliptic neck cylinder) carries smooth local
//! displacements: jaw and chin, brow ridge, eye sockets and eyeballs, nose,
//! cheekbones, lips and mouth line, ears. The UV chart is the grid itself,
//! so any `(u, v)` has a rest position ([`surface`]): the textures are painted
//! in space from it. Both `u` and `v` are warped so that the face gets more
//! vertices and texels than the back of the head.
//!
//! Units are millimetres in the stage frame at rest: y up, the subject faces
//! `+z`, its left is `+x`, the head's centre is near the stage centre.

use super::noise::bump3;
use glam::{Vec2, Vec3};
use std::f32::consts::PI;
use travatar_core::mesh::Mesh;

/// Centre of the cranium ellipsoid (mm).
pub const CRANIUM_CENTRE: Vec3 = Vec3::new(0.0, 15.0, -5.0);
/// Semi-axes of the cranium ellipsoid (mm): 156 x 230 x 200 mm.
pub const CRANIUM_RADII: Vec3 = Vec3::new(78.0, 115.0, 100.0);
/// Axis of the neck cylinder (x, z) in mm.
pub const NECK_AXIS: Vec2 = Vec2::new(0.0, -18.0);
/// Semi-axes of the neck's cross-section (x, z) in mm.
pub const NECK_RADII: Vec2 = Vec2::new(56.0, 58.0);
/// Height (mm) where the neck cylinder starts below the head.
pub const NECK_TOP_Y: f32 = -145.0;
/// Height (mm) of the bust's flat bottom.
pub const NECK_BOTTOM_Y: f32 = -255.0;

/// Facial landmarks at rest (mm); `_L` points are on the subject's left
/// (`+x`), mirror them for the right.
pub mod landmarks {
    use glam::Vec3;
    /// Centre of the left eye (on the eyeball's surface).
    pub const EYE_L: Vec3 = Vec3::new(32.0, 15.0, 86.0);
    /// Centre of the left eyebrow.
    pub const BROW_L: Vec3 = Vec3::new(31.0, 33.0, 92.0);
    /// Tip of the nose.
    pub const NOSE_TIP: Vec3 = Vec3::new(0.0, -20.0, 112.0);
    /// Left nostril wing.
    pub const NOSTRIL_L: Vec3 = Vec3::new(13.0, -27.0, 96.0);
    /// Centre of the mouth (the line between the lips).
    pub const MOUTH: Vec3 = Vec3::new(0.0, -55.5, 92.0);
    /// Left corner of the mouth.
    pub const MOUTH_CORNER_L: Vec3 = Vec3::new(23.0, -56.0, 82.0);
    /// Centre of the upper lip.
    pub const UPPER_LIP: Vec3 = Vec3::new(0.0, -49.0, 94.0);
    /// Centre of the lower lip.
    pub const LOWER_LIP: Vec3 = Vec3::new(0.0, -62.0, 92.0);
    /// Front of the chin.
    pub const CHIN: Vec3 = Vec3::new(0.0, -95.0, 84.0);
    /// Left cheek (over the buccal area).
    pub const CHEEK_L: Vec3 = Vec3::new(44.0, -35.0, 70.0);
    /// Left jaw hinge (temporomandibular joint).
    pub const JAW_HINGE_L: Vec3 = Vec3::new(62.0, -5.0, -5.0);
}

/// A local displacement of the base shape: `disp * bump(centre, radii)`,
/// and its mirror image (`x -> -x`) when `mirror`.
struct Feature {
    centre: Vec3,
    radii: Vec3,
    disp: Vec3,
    mirror: bool,
}

const fn f(c: [f32; 3], r: [f32; 3], d: [f32; 3], mirror: bool) -> Feature {
    Feature {
        centre: Vec3::from_array(c),
        radii: Vec3::from_array(r),
        disp: Vec3::from_array(d),
        mirror,
    }
}

/// The face, as displacements of the base shape.
const FEATURES: &[Feature] = &[
    // Lower face: jaw and chin forward of the cranium, narrower jaw sides.
    f(
        [0.0, -86.0, 58.0],
        [54.0, 44.0, 62.0],
        [0.0, -8.0, 27.0],
        false,
    ),
    f(
        [50.0, -86.0, 18.0],
        [24.0, 32.0, 42.0],
        [4.0, -6.0, 0.0],
        true,
    ),
    f(
        [0.0, -118.0, 40.0],
        [40.0, 24.0, 40.0],
        [0.0, 4.0, 2.0],
        false,
    ),
    // Forehead flattening and brow ridge.
    f(
        [0.0, 62.0, 92.0],
        [60.0, 30.0, 30.0],
        [0.0, 0.0, -4.0],
        false,
    ),
    f(
        [0.0, 36.0, 93.0],
        [50.0, 11.0, 30.0],
        [0.0, 2.0, 6.0],
        false,
    ),
    // Eye sockets, then eyeballs in them.
    f(
        [32.0, 15.0, 92.0],
        [19.0, 14.0, 28.0],
        [0.0, 0.0, -12.0],
        true,
    ),
    f([32.0, 14.5, 88.0], [12.0, 8.0, 28.0], [0.0, 0.0, 6.5], true),
    // Nose: bridge, tip (forward and a little down), wings.
    f(
        [0.0, 10.0, 96.0],
        [9.0, 26.0, 30.0],
        [0.0, 0.0, 11.0],
        false,
    ),
    f(
        [0.0, -19.0, 92.0],
        [14.0, 14.0, 30.0],
        [0.0, -3.0, 21.0],
        false,
    ),
    f([13.0, -27.0, 88.0], [8.0, 7.0, 25.0], [2.5, 0.0, 7.0], true),
    f(
        [0.0, -33.0, 92.0],
        [8.0, 5.0, 25.0],
        [0.0, 0.0, -3.0],
        false,
    ),
    // Cheekbones and cheeks.
    f(
        [45.0, -2.0, 75.0],
        [21.0, 15.0, 32.0],
        [3.0, 0.0, 5.0],
        true,
    ),
    f(
        [40.0, -45.0, 70.0],
        [18.0, 22.0, 30.0],
        [0.0, 0.0, -3.0],
        true,
    ),
    // Lips and the line between them.
    f(
        [0.0, -48.5, 90.0],
        [22.0, 7.5, 30.0],
        [0.0, 0.0, 6.0],
        false,
    ),
    f(
        [0.0, -62.0, 88.0],
        [19.0, 8.0, 30.0],
        [0.0, 0.0, 6.0],
        false,
    ),
    f(
        [0.0, -55.5, 95.0],
        [25.0, 2.6, 35.0],
        [0.0, 0.0, -3.5],
        false,
    ),
    f(
        [0.0, -72.0, 88.0],
        [18.0, 5.0, 30.0],
        [0.0, 0.0, -3.0],
        false,
    ),
    // Chin.
    f(
        [0.0, -93.0, 78.0],
        [21.0, 15.0, 30.0],
        [0.0, -2.0, 8.0],
        false,
    ),
    // Ears and temples.
    f(
        [76.0, 8.0, -12.0],
        [18.0, 30.0, 16.0],
        [10.0, 0.0, 0.0],
        true,
    ),
    f(
        [68.0, 42.0, 40.0],
        [20.0, 25.0, 30.0],
        [-4.0, 0.0, 0.0],
        true,
    ),
];

/// Where the parts of `v` end: cranium, the curve into the neck, the neck.
const V_HEAD: f32 = 0.64;
const V_CURVE: f32 = 0.76;
const V_NECK: f32 = 0.92;
/// The cranium is used from the crown down to this polar angle.
const THETA_MAX: f32 = 0.8 * PI;
/// Strength of the azimuthal warp (more segments at the front).
const PHI_WARP: f32 = 0.45;

/// Azimuth (radians, 0 = `+z`, positive towards `+x`) of texture `u`.
pub fn azimuth(u: f32) -> f32 {
    let x = 2.0 * PI * (u - 0.5);
    x - PHI_WARP * x.sin()
}

/// Cranium polar angle (from the crown) of `s = v / V_HEAD` in `[0, 1]`:
/// `theta(s)` integrates a density (angle per unit `s`) that dips around the
/// face, so that rings crowd there; piecewise linear over a table.
fn polar(s: f32) -> f32 {
    const N: usize = 256;
    static TABLE: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let density = |t: f32| 1.0 - 0.45 * (-((t - 0.68) / 0.22) * ((t - 0.68) / 0.22)).exp();
        let mut acc = vec![0.0f32; N + 1];
        for i in 0..N {
            acc[i + 1] = acc[i] + density((i as f32 + 0.5) / N as f32);
        }
        let total = acc[N];
        acc.iter().map(|a| a / total).collect()
    });
    let x = s.clamp(0.0, 1.0) * N as f32;
    let k = (x.floor() as usize).min(N - 1);
    THETA_MAX * (table[k] + (table[k + 1] - table[k]) * (x - k as f32))
}

fn cranium(theta: f32, phi: f32) -> Vec3 {
    CRANIUM_CENTRE
        + CRANIUM_RADII
            * Vec3::new(
                theta.sin() * phi.sin(),
                theta.cos(),
                theta.sin() * phi.cos(),
            )
}

fn neck(phi: f32, y: f32) -> Vec3 {
    Vec3::new(
        NECK_AXIS.x + NECK_RADII.x * phi.sin(),
        y,
        NECK_AXIS.y + NECK_RADII.y * phi.cos(),
    )
}

/// The base shape (before the face's displacements) at `(u, v)`.
pub fn base(u: f32, v: f32) -> Vec3 {
    let phi = azimuth(u);
    if v <= V_HEAD {
        return cranium(polar(v / V_HEAD), phi);
    }
    if v <= V_CURVE {
        // Cubic Hermite from the cranium's edge into the neck.
        let s = (v - V_HEAD) / (V_CURVE - V_HEAD);
        let p0 = cranium(THETA_MAX, phi);
        let t = THETA_MAX;
        let d0 = (CRANIUM_RADII * Vec3::new(t.cos() * phi.sin(), -t.sin(), t.cos() * phi.cos()))
            .normalize();
        let p1 = neck(phi, NECK_TOP_Y);
        let len = (p1 - p0).length();
        let (m0, m1) = (d0 * len, Vec3::new(0.0, -len, 0.0));
        let (s2, s3) = (s * s, s * s * s);
        return p0 * (2.0 * s3 - 3.0 * s2 + 1.0)
            + m0 * (s3 - 2.0 * s2 + s)
            + p1 * (-2.0 * s3 + 3.0 * s2)
            + m1 * (s3 - s2);
    }
    if v <= V_NECK {
        let s = (v - V_CURVE) / (V_NECK - V_CURVE);
        return neck(phi, NECK_TOP_Y + s * (NECK_BOTTOM_Y - NECK_TOP_Y));
    }
    let s = (v - V_NECK) / (1.0 - V_NECK);
    let rim = neck(phi, NECK_BOTTOM_Y);
    let centre = Vec3::new(NECK_AXIS.x, NECK_BOTTOM_Y, NECK_AXIS.y);
    rim + (centre - rim) * s
}

/// The face's displacement at a base-shape point.
pub fn displacement(p: Vec3) -> Vec3 {
    let mut d = Vec3::ZERO;
    for ft in FEATURES {
        d += ft.disp * bump3(p, ft.centre, ft.radii);
        if ft.mirror {
            let m = Vec3::new(-1.0, 1.0, 1.0);
            d += ft.disp * m * bump3(p, ft.centre * m, ft.radii);
        }
    }
    d
}

/// The rest position (mm) of the surface point with texture coordinates
/// `(u, v)`.
pub fn surface(u: f32, v: f32) -> Vec3 {
    let p = base(u, v);
    p + displacement(p)
}

/// The bust as a mesh, with the index of each vertex's welded twin (seam and
/// pole vertices are duplicated for the UV chart).
#[derive(Clone, Debug)]
pub struct Bust {
    /// Rest mesh (no morph targets yet).
    pub mesh: Mesh,
    /// For every vertex the lowest index of a vertex at the same place.
    pub weld: Vec<u32>,
    /// Grid size.
    pub rings: usize,
    /// Grid size.
    pub segments: usize,
}

/// Builds the bust from a `rings x segments` grid (rings >= 8, segments >= 8).
pub fn bust(rings: usize, segments: usize) -> Bust {
    assert!(rings >= 8 && segments >= 8, "bust: grid too small");
    let cols = segments + 1;
    let mut positions = Vec::with_capacity((rings + 1) * cols);
    let mut uvs = Vec::with_capacity((rings + 1) * cols);
    let mut weld = Vec::with_capacity((rings + 1) * cols);
    for r in 0..=rings {
        let v = r as f32 / rings as f32;
        for s in 0..=segments {
            let u = s as f32 / segments as f32;
            positions.push(surface(u, v));
            uvs.push(Vec2::new(u, v));
            // Poles weld to their row's first vertex, the seam column to
            // column 0.
            let twin = if r == 0 || r == rings || s == segments {
                r * cols
            } else {
                r * cols + s
            };
            weld.push(twin as u32);
        }
    }
    // The poles and the seam must coincide exactly with their twins.
    for i in 0..positions.len() {
        positions[i] = positions[weld[i] as usize];
    }
    let id = |r: usize, s: usize| (r * cols + s) as u32;
    let mut triangles = Vec::with_capacity(2 * rings * segments);
    for r in 0..rings {
        for s in 0..segments {
            if r > 0 {
                triangles.push([id(r, s), id(r + 1, s), id(r, s + 1)]);
            }
            if r + 1 < rings {
                triangles.push([id(r, s + 1), id(r + 1, s), id(r + 1, s + 1)]);
            }
        }
    }
    let mut mesh = Mesh::new(positions, uvs, triangles).expect("the bust is a valid mesh");
    // Face weight: the front of the head between the hairline and the chin.
    let w = mesh
        .positions
        .iter()
        .map(|p| {
            let front = super::noise::smoothstep(20.0, 55.0, p.z);
            let band = super::noise::smoothstep(85.0, 70.0, p.y)
                * super::noise::smoothstep(-125.0, -105.0, p.y);
            front * band
        })
        .collect();
    mesh.face_weight = Some(w);
    Bust {
        mesh,
        weld,
        rings,
        segments,
    }
}

/// Area-weighted vertex normals of `positions` over the welded topology
/// (twins get the same normal).
pub fn vertex_normals(positions: &[Vec3], triangles: &[[u32; 3]], weld: &[u32]) -> Vec<Vec3> {
    let mut acc = vec![Vec3::ZERO; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let n = (b - a).cross(c - a);
        for &i in t {
            acc[weld[i as usize] as usize] += n;
        }
    }
    (0..positions.len())
        .map(|i| acc[weld[i] as usize].normalize_or(Vec3::Y))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bust_is_closed_head_sized_and_faces_outwards() {
        let b = bust(48, 64);
        let m = &b.mesh;
        m.validate().unwrap();
        let (lo, hi) = m.positions.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        );
        let size = hi - lo;
        // Head width with ears, height with neck, depth with nose.
        assert!(size.x > 150.0 && size.x < 200.0, "{size}");
        assert!(size.y > 350.0 && size.y < 420.0, "{size}");
        assert!(size.z > 190.0 && size.z < 240.0, "{size}");
        // The nose is the front-most point, near the middle.
        let front = m
            .positions
            .iter()
            .max_by(|a, b| a.z.total_cmp(&b.z))
            .unwrap();
        assert!(front.x.abs() < 5.0 && (front.y - landmarks::NOSE_TIP.y).abs() < 12.0);
        // Closed: every welded edge is shared by exactly two triangles.
        let mut edges = std::collections::HashMap::new();
        for t in &m.triangles {
            let w = t.map(|i| b.weld[i as usize]);
            for k in 0..3 {
                let (a, c) = (w[k], w[(k + 1) % 3]);
                if a != c {
                    *edges.entry((a.min(c), a.max(c))).or_insert(0) += 1;
                }
            }
        }
        assert!(edges.values().all(|&n| n == 2));
        // Outward: the signed volume is positive (counter-clockwise outside).
        let vol: f32 = m
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| m.positions[i as usize]);
                a.dot(b.cross(c)) / 6.0
            })
            .sum();
        assert!(vol > 3.0e6, "{vol}");
    }
}
