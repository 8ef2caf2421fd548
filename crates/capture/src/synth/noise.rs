//! Deterministic hash noise: integer hashing, value noise and fractal sums in
//! 3D, so that procedural textures are painted in space (no UV seams) and the
//! same seed gives the same subject on every machine.

use glam::Vec3;

/// A 32-bit integer hash (lowbias32 by Chris Wellons).
pub fn hash32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// Hash of a lattice point and a seed to `[0, 1)`.
pub fn lattice(i: i32, j: i32, k: i32, seed: u32) -> f32 {
    let h = hash32(
        (i as u32).wrapping_mul(0x8da6_b343)
            ^ (j as u32).wrapping_mul(0xd816_3841)
            ^ (k as u32).wrapping_mul(0xcb1a_b31f)
            ^ hash32(seed),
    );
    (h >> 8) as f32 / (1u32 << 24) as f32
}

fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Value noise in `[0, 1]` at `p` (lattice spacing 1), trilinear with a
/// smoothstep fade.
pub fn value3(p: Vec3, seed: u32) -> f32 {
    let f = p.floor();
    let (i, j, k) = (f.x as i32, f.y as i32, f.z as i32);
    let t = p - f;
    let (u, v, w) = (smooth(t.x), smooth(t.y), smooth(t.z));
    let mut acc = 0.0;
    for dk in 0..2 {
        for dj in 0..2 {
            for di in 0..2 {
                let wx = if di == 0 { 1.0 - u } else { u };
                let wy = if dj == 0 { 1.0 - v } else { v };
                let wz = if dk == 0 { 1.0 - w } else { w };
                acc += wx * wy * wz * lattice(i + di, j + dj, k + dk, seed);
            }
        }
    }
    acc
}

/// Fractal sum of `octaves` value-noise octaves at `p / scale`, in `[0, 1]`
/// (mean about 0.5).
pub fn fbm(p: Vec3, scale: f32, octaves: u32, seed: u32) -> f32 {
    let (mut sum, mut norm, mut amp, mut q) = (0.0, 0.0, 1.0, p / scale);
    for o in 0..octaves {
        sum += amp * value3(q, seed.wrapping_add(o * 0x9e37));
        norm += amp;
        amp *= 0.5;
        q *= 2.03;
    }
    sum / norm
}

/// Distance from `p` to the nearest of jittered feature points (one per unit
/// cell), for spots such as freckles and pores: (distance, the point's hash).
pub fn cellular(p: Vec3, seed: u32) -> (f32, f32) {
    let f = p.floor();
    let (i, j, k) = (f.x as i32, f.y as i32, f.z as i32);
    let mut best = (f32::INFINITY, 0.0);
    for dk in -1..=1 {
        for dj in -1..=1 {
            for di in -1..=1 {
                let (a, b, c) = (i + di, j + dj, k + dk);
                let q = Vec3::new(
                    a as f32 + lattice(a, b, c, seed),
                    b as f32 + lattice(a, b, c, seed ^ 0x51ed),
                    c as f32 + lattice(a, b, c, seed ^ 0xa7c3),
                );
                let d = (p - q).length();
                if d < best.0 {
                    best = (d, lattice(a, b, c, seed ^ 0x3141));
                }
            }
        }
    }
    best
}

/// A smooth bump with compact support: `(1 - r^2)^3` for `r < 1`, else 0.
pub fn bump(r2: f32) -> f32 {
    if r2 >= 1.0 {
        0.0
    } else {
        let a = 1.0 - r2;
        a * a * a
    }
}

/// The bump of [`bump`] at `p` around `centre` with per-axis radii.
pub fn bump3(p: Vec3, centre: Vec3, radii: Vec3) -> f32 {
    bump(((p - centre) / radii).length_squared())
}

/// Hermite smoothstep from 0 at `a` to 1 at `b` (`a > b` flips it).
pub fn smoothstep(a: f32, b: f32, x: f32) -> f32 {
    smooth(((x - a) / (b - a)).clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_deterministic_and_bounded() {
        let p = Vec3::new(1.3, -2.7, 0.4);
        assert_eq!(value3(p, 7), value3(p, 7));
        assert_ne!(value3(p, 7), value3(p, 8));
        for i in 0..200 {
            let q = Vec3::new(i as f32 * 0.37, i as f32 * -0.11, 3.0);
            let v = fbm(q, 2.0, 4, 1);
            assert!((0.0..=1.0).contains(&v));
        }
        assert_eq!(bump(0.0), 1.0);
        assert_eq!(bump(1.0), 0.0);
        assert_eq!(smoothstep(0.0, 1.0, 2.0), 1.0);
        assert_eq!(smoothstep(1.0, 0.0, 2.0), 0.0);
    }
}
