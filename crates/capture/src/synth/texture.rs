//! The subject's reflectance: procedural albedo and specular maps painted in
//! space and baked into the bust's UV chart, and a specular exponent per
//! vertex.
//!
//! Skin with low- and high-frequency variation, redder cheeks and nose,
//! freckles and a few moles, dark brows, red lips with a darker line between
//! them, eyes (sclera, iris, pupil, lash line) and hair on the cranium: detail
//! a network has to learn. The seed changes the noise (the subject's
//! "identity" at the level of skin detail); the layout is fixed.

use super::eyelid::{LidTexel, Opening};
use super::head::{self, landmarks};
use super::noise::{bump, bump3, cellular, fbm, smoothstep};
use glam::{Vec2, Vec3};
use rayon::prelude::*;
use travatar_core::dataset::regions::Region;

/// Specular albedo of the eyes' paint. The bust's specular light is shaded
/// per vertex and the eye spans few of them, so a glossier eye (0.25 before)
/// went white under bright environment light, its iris washed out.
const EYE_SPECULAR: f32 = 0.06;

/// Reflectance at one surface point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Diffuse albedo, linear RGB in `[0, 1]`.
    pub albedo: [f32; 3],
    /// Specular albedo (grey), scales the Blinn-Phong lobe.
    pub specular: f32,
    /// Blinn-Phong exponent.
    pub shininess: f32,
    /// What the point is, for colour fidelity measures: hair where the
    /// hair's weight is above one half, a feature where a lip's, brow's or
    /// eye's is above 0.1, skin elsewhere.
    pub region: Region,
}

fn mix3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn scale3(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// Height of the hairline (mm) at azimuth `alpha` (0 = front).
fn hairline(alpha: f32) -> f32 {
    let a = alpha.abs();
    if a < 0.55 {
        78.0 - 6.0 * (a / 0.55).powi(2)
    } else if a < 1.35 {
        72.0 - 38.0 * smoothstep(0.55, 1.35, a)
    } else {
        34.0 - 95.0 * smoothstep(1.5, 2.5, a)
    }
}

/// The material at rest point `p` (mm) for `seed`.
pub fn material(p: Vec3, seed: u32) -> Material {
    paint(p, seed, true)
}

/// The material at `p` with the eyes shut: the lid's skin where the eyes
/// are painted, the same as [`material`] elsewhere.
pub fn lid_material(p: Vec3, seed: u32) -> Material {
    paint(p, seed, false)
}

fn paint(p: Vec3, seed: u32, eyes_open: bool) -> Material {
    let q = Vec3::new(p.x.abs(), p.y, p.z); // the left half's frame
    let front = smoothstep(45.0, 65.0, p.z);
    // Skin: base tone, broad and fine variation.
    let broad = fbm(p, 28.0, 3, seed);
    let fine = fbm(p, 2.2, 2, seed ^ 0x1111);
    let mut albedo = scale3([0.60, 0.38, 0.29], 0.85 + 0.3 * broad);
    albedo = scale3(albedo, 0.94 + 0.12 * fine);
    // Redder cheeks and nose tip.
    let flush = bump3(q, Vec3::new(44.0, -18.0, 75.0), Vec3::new(24.0, 22.0, 40.0))
        + 0.8 * bump3(p, landmarks::NOSE_TIP, Vec3::new(12.0, 12.0, 30.0));
    albedo = mix3(albedo, [0.62, 0.27, 0.22], 0.35 * flush.min(1.0));
    // Freckles over the nose and cheeks.
    let freckle_zone = bump3(p, Vec3::new(0.0, -5.0, 90.0), Vec3::new(62.0, 38.0, 60.0));
    let (d, h) = cellular(p / 3.6, seed ^ 0x2222);
    if h < 0.45 * freckle_zone {
        let spot = smoothstep(0.28, 0.12, d);
        albedo = mix3(
            albedo,
            scale3([0.45, 0.25, 0.15], 0.9 + 0.3 * h),
            0.7 * spot,
        );
    }
    // A few moles anywhere on the skin.
    let (d, h) = cellular(p / 26.0, seed ^ 0x3333);
    if h < 0.12 {
        albedo = mix3(albedo, [0.16, 0.09, 0.06], smoothstep(0.05, 0.025, d));
    }
    let mut spec = 0.035 + 0.02 * broad;
    let mut shininess = 24.0;
    let mut feature = 0.0f32;
    // Oily T-zone.
    let tzone = bump3(p, Vec3::new(0.0, 45.0, 95.0), Vec3::new(32.0, 30.0, 40.0))
        + bump3(p, Vec3::new(0.0, -10.0, 100.0), Vec3::new(12.0, 30.0, 40.0));
    spec += 0.03 * tzone.min(1.0);
    shininess += 14.0 * tzone.min(1.0);
    // Lips.
    let m = landmarks::MOUTH;
    let dx = p.x;
    let top = m.y + 7.0 * (1.0 - (dx / 24.0).powi(2)) - 1.8 * bump((dx / 5.0).powi(2));
    let bottom = m.y - 9.0 * (1.0 - (dx / 21.0).powi(2));
    let lip =
        smoothstep(top + 0.8, top - 0.8, p.y) * smoothstep(bottom - 0.8, bottom + 0.8, p.y) * front;
    feature = feature.max(lip);
    if lip > 0.0 {
        let tone = scale3([0.46, 0.12, 0.11], 0.9 + 0.2 * fine);
        albedo = mix3(albedo, tone, lip);
        spec += 0.04 * lip;
        shininess += 20.0 * lip;
        let line = smoothstep(0.9, 0.3, (p.y - m.y).abs()) * smoothstep(25.0, 20.0, dx.abs());
        albedo = mix3(albedo, [0.10, 0.03, 0.03], line * front);
    }
    // Brows: an arc of hair above each eye.
    let bx = (q.x - 29.0) / 17.0;
    if bx.abs() < 1.0 && front > 0.0 {
        let centre = landmarks::BROW_L.y + 3.0 * (1.0 - bx * bx) - 2.0;
        let half = 3.0 - 1.6 * (bx + 1.0) / 2.0;
        let strands = fbm(Vec3::new(q.x * 0.6, q.y * 3.0, q.z), 1.0, 2, seed ^ 0x4444);
        let w = smoothstep(half + 0.8, half - 0.5, (q.y - centre).abs())
            * smoothstep(1.0, 0.85, bx.abs())
            * (0.6 + 0.4 * strands)
            * front;
        feature = feature.max(w);
        albedo = mix3(albedo, [0.05, 0.033, 0.024], w);
        spec = spec * (1.0 - w) + 0.02 * w;
    }
    // Eyes: almond opening with sclera, iris, pupil and a lash line (lid
    // skin instead when `eyes_open` is false: what a closed lid shows).
    if let Some(o) = Opening::at(p).filter(|_| eyes_open) {
        let (ex, ey, half_h) = (o.ex, o.ey, o.half_h);
        let inside = smoothstep(half_h + 0.4, half_h - 0.4, ey.abs());
        feature = feature.max(inside);
        let r = (ex * ex + (ey + 0.3) * (ey + 0.3)).sqrt();
        let sclera = [0.70, 0.64, 0.60];
        let iris_tone = mix3(
            [0.16, 0.10, 0.05],
            [0.30, 0.24, 0.12],
            fbm(Vec3::new(r, ex.atan2(ey) * 3.0, 0.0), 0.8, 2, seed ^ 0x5555),
        );
        let mut c = mix3(sclera, iris_tone, smoothstep(5.6, 5.0, r));
        c = mix3(c, [0.015, 0.012, 0.01], smoothstep(2.4, 1.9, r));
        let lash = smoothstep(half_h - 1.2, half_h - 0.2, ey.abs());
        c = mix3(
            c,
            [0.03, 0.02, 0.02],
            lash * if ey > 0.0 { 0.9 } else { 0.5 },
        );
        albedo = mix3(albedo, c, inside);
        spec = spec * (1.0 - inside) + EYE_SPECULAR * inside;
        shininess = shininess * (1.0 - inside) + 90.0 * inside;
    }
    // Hair on the cranium.
    let alpha = p.x.atan2(p.z - head::CRANIUM_CENTRE.z);
    let line = hairline(alpha) + 4.0 * (fbm(p, 6.0, 2, seed ^ 0x6666) - 0.5);
    let hair = smoothstep(line - 2.0, line + 3.0, p.y) * smoothstep(-150.0, -90.0, p.y);
    if hair > 0.0 {
        let strands = fbm(
            Vec3::new(p.x * 1.5, p.y * 0.25, p.z * 1.5),
            1.0,
            3,
            seed ^ 0x7777,
        );
        let tone = scale3([0.07, 0.045, 0.03], 0.6 + 0.8 * strands);
        albedo = mix3(albedo, tone, hair);
        spec = spec * (1.0 - hair) + 0.05 * strands * hair;
        shininess = shininess * (1.0 - hair) + 12.0 * hair;
    }
    let region = if hair > 0.5 {
        Region::Hair
    } else if feature > 0.1 {
        Region::Feature
    } else {
        Region::Skin
    };
    Material {
        albedo,
        specular: spec,
        shininess,
        region,
    }
}

/// Albedo and specular maps in the bust's UV chart, `size x size` texels,
/// row 0 at `v = 0` (glTF orientation).
#[derive(Clone, Debug)]
pub struct Textures {
    /// Texels per side.
    pub size: usize,
    /// Linear RGB albedo, row major.
    pub albedo: Vec<[f32; 3]>,
    /// Specular albedo, row major.
    pub specular: Vec<f32>,
    /// [`Region`] label per texel, row major.
    pub region: Vec<u8>,
    /// Per texel, its index in `lids` (`u32::MAX` outside the eyes).
    pub lid_of: Vec<u32>,
    /// The eye openings' texels: how the lids close over them.
    pub lids: Vec<LidTexel>,
}

/// How far each eye is closed, `[left, right]` (the subject's `eyeBlink`
/// weights, 0 open, 1 shut).
pub type Closure = [f32; 2];

impl Textures {
    /// Paints the maps from [`material`] at the rest surface of every texel.
    pub fn paint(size: usize, seed: u32) -> Textures {
        let texels: Vec<(Material, Option<LidTexel>)> = (0..size * size)
            .into_par_iter()
            .map(|k| {
                let (i, j) = (k % size, k / size);
                let uv = Vec2::new(
                    (i as f32 + 0.5) / size as f32,
                    (j as f32 + 0.5) / size as f32,
                );
                let p = head::surface(uv.x, uv.y);
                let lid = Opening::at(p).map(|o| {
                    let skin = lid_material(p, seed);
                    LidTexel::new(&o, skin.albedo, skin.specular)
                });
                (material(p, seed), lid)
            })
            .collect();
        let mut lids = Vec::new();
        let lid_of = texels
            .iter()
            .map(|(_, lid)| match lid {
                Some(l) => {
                    lids.push(*l);
                    (lids.len() - 1) as u32
                }
                None => u32::MAX,
            })
            .collect();
        Textures {
            size,
            albedo: texels.iter().map(|(m, _)| m.albedo).collect(),
            specular: texels.iter().map(|(m, _)| m.specular).collect(),
            region: texels.iter().map(|(m, _)| m.region as u8).collect(),
            lid_of,
            lids,
        }
    }

    /// The [`Region`] label of the texel nearest `uv` (`u` wraps, `v`
    /// clamps).
    #[inline]
    pub fn region_at(&self, uv: Vec2) -> u8 {
        let n = self.size;
        let i = ((uv.x * n as f32).floor() as i64).rem_euclid(n as i64) as usize;
        let j = ((uv.y * n as f32).floor().max(0.0) as usize).min(n - 1);
        self.region[j * n + i]
    }

    /// (albedo, specular) of texel `k` with the eyes closed by `closure`.
    #[inline]
    fn texel(&self, k: usize, closure: Closure) -> ([f32; 3], f32) {
        let (eye, spec) = (self.albedo[k], self.specular[k]);
        match self.lid_of[k] {
            u32::MAX => (eye, spec),
            l => {
                let lid = &self.lids[l as usize];
                lid.shade(closure[lid.side], eye, spec)
            }
        }
    }

    /// Bilinear lookup at `uv` with the eyes closed by `closure`: `u` wraps
    /// (the seam), `v` clamps. Returns (albedo, specular).
    #[inline]
    pub fn sample(&self, uv: Vec2, closure: Closure) -> ([f32; 3], f32) {
        let n = self.size;
        let x = uv.x * n as f32 - 0.5;
        let y = (uv.y * n as f32 - 0.5).clamp(0.0, (n - 1) as f32);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let i0 = (x0 as i64).rem_euclid(n as i64) as usize;
        let i1 = (i0 + 1) % n;
        let j0 = y0 as usize;
        let j1 = (j0 + 1).min(n - 1);
        let w = [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ];
        let idx = [j0 * n + i0, j0 * n + i1, j1 * n + i0, j1 * n + i1];
        let mut a = [0.0f32; 3];
        let mut s = 0.0;
        for k in 0..4 {
            let (t, ks) = self.texel(idx[k], closure);
            a[0] += w[k] * t[0];
            a[1] += w[k] * t[1];
            a[2] += w[k] * t[2];
            s += w[k] * ks;
        }
        (a, s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regions_have_their_colours() {
        let lips = material(landmarks::UPPER_LIP + Vec3::new(0.0, -2.0, 0.0), 1);
        assert!(lips.albedo[0] > 2.0 * lips.albedo[1], "{lips:?}");
        let pupil = material(landmarks::EYE_L + Vec3::new(0.0, -0.3, 0.0), 1);
        assert!(pupil.albedo[0] < 0.05, "{pupil:?}");
        let crown = material(Vec3::new(0.0, 130.0, -5.0), 1);
        assert!(crown.albedo[0] < 0.15, "{crown:?}");
        assert_eq!(crown.region, Region::Hair);
        assert_eq!(lips.region, Region::Feature);
        assert_eq!(pupil.region, Region::Feature);
        let cheek = material(Vec3::new(55.0, -20.0, 60.0), 1);
        assert!(
            cheek.albedo[0] > 0.3 && cheek.albedo[0] > cheek.albedo[2],
            "{cheek:?}"
        );
        assert_eq!(cheek.region, Region::Skin);
    }

    #[test]
    fn closed_lids_cover_the_pupils_with_skin() {
        let t = Textures::paint(512, 1);
        // The texel nearest each pupil's centre.
        let e = landmarks::EYE_L + Vec3::new(0.0, -0.3, 0.0);
        for (side, pupil) in [e, Vec3::new(-e.x, e.y, e.z)].into_iter().enumerate() {
            let uv = (0..t.size * t.size)
                .map(|k| {
                    let n = t.size as f32;
                    Vec2::new(
                        ((k % t.size) as f32 + 0.5) / n,
                        ((k / t.size) as f32 + 0.5) / n,
                    )
                })
                .min_by(|a, b| {
                    let d = |uv: &Vec2| head::surface(uv.x, uv.y).distance(pupil);
                    d(a).total_cmp(&d(b))
                })
                .unwrap();
            let open = t.sample(uv, [0.0, 0.0]).0;
            let mut shut = [0.0; 2];
            shut[side] = 1.0;
            let closed = t.sample(uv, shut).0;
            let other = t.sample(uv, [1.0 - shut[0], 1.0 - shut[1]]).0;
            assert!(open[0] < 0.05, "side {side}: pupil {open:?}");
            assert!(
                closed[0] > 0.3 && closed[0] > closed[2],
                "side {side}: lid {closed:?}"
            );
            assert_eq!(
                other, open,
                "side {side}: the other eye's lid moved this one"
            );
        }
    }
}
