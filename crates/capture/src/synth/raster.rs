//! Rasterising the posed bust into one camera: a z-buffer over
//! supersampled pixels, perspective-correct interpolation of the per-vertex
//! radiance and UVs, per-pixel albedo and specular textures, then a box
//! filter down to the output size. The result is the foreground
//! premultiplied by its coverage, and the coverage (alpha), so that the
//! captured image is `fg + (1 - alpha) * background`.

use super::camera::View;
use super::texture::{Closure, Textures};
use glam::{Vec2, Vec3};

/// A rendered foreground at output size.
#[derive(Clone, Debug, PartialEq)]
pub struct Foreground {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// RGB radiance premultiplied by coverage, row major.
    pub rgb: Vec<[f32; 3]>,
    /// Coverage in `[0, 1]`.
    pub alpha: Vec<f32>,
    /// Per pixel, the [`travatar_core::dataset::regions::Region`] label when every sample
    /// of the pixel hits the subject in that region, else 0 (background,
    /// silhouette edges and region borders).
    pub region: Vec<u8>,
}

/// What the rasteriser needs of the mesh in one frame, for one view.
pub struct Surface<'a> {
    /// Posed positions (world mm).
    pub positions: &'a [Vec3],
    /// Triangles.
    pub triangles: &'a [[u32; 3]],
    /// UV per vertex.
    pub uvs: &'a [Vec2],
    /// Diffuse radiance per unit albedo, per vertex.
    pub diffuse: &'a [[f32; 3]],
    /// Specular radiance per unit specular albedo: `specular[v * stride + offset]`.
    pub specular: &'a [[f32; 3]],
    /// Stride of `specular` (the number of views).
    pub stride: usize,
    /// This view's offset in `specular`.
    pub offset: usize,
    /// Reflectance maps.
    pub textures: &'a Textures,
    /// How far the lids are closed over the painted eyes.
    pub closure: Closure,
}

const NONE: u32 = u32::MAX;

#[inline]
fn edge(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Renders `surface` into `view` with `ss x ss` samples per output pixel.
pub fn rasterise(view: &View, surface: &Surface, ss: usize) -> Foreground {
    let (w, h) = view.size();
    let (sw, sh) = (w * ss, h * ss);
    let proj: Vec<Option<(Vec2, f32)>> = surface
        .positions
        .iter()
        .map(|&x| view.project(x, ss as f32))
        .collect();
    let mut depth = vec![0.0f32; sw * sh]; // 1/z; 0 = empty
    let mut id = vec![NONE; sw * sh];
    for (t, tri) in surface.triangles.iter().enumerate() {
        let (Some(a), Some(b), Some(c)) = (
            proj[tri[0] as usize],
            proj[tri[1] as usize],
            proj[tri[2] as usize],
        ) else {
            continue;
        };
        let area = edge(a.0, b.0, c.0);
        // Front faces (counter-clockwise outside) have negative area in
        // OpenCV pixels (y down); cull the rest and degenerate ones.
        if area >= -1e-12 {
            continue;
        }
        let lo = a.0.min(b.0).min(c.0);
        let hi = a.0.max(b.0).max(c.0);
        let x0 = (lo.x.ceil().max(0.0)) as usize;
        let y0 = (lo.y.ceil().max(0.0)) as usize;
        let x1 = hi.x.floor().min(sw as f32 - 1.0);
        let y1 = hi.y.floor().min(sh as f32 - 1.0);
        if x1 < 0.0 || y1 < 0.0 || x0 as f32 > x1 || y0 as f32 > y1 {
            continue;
        }
        let (x1, y1) = (x1 as usize, y1 as usize);
        let inv_area = 1.0 / area;
        let (iza, izb, izc) = (1.0 / a.1, 1.0 / b.1, 1.0 / c.1);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let p = Vec2::new(x as f32, y as f32);
                let ba = edge(b.0, c.0, p) * inv_area;
                let bb = edge(c.0, a.0, p) * inv_area;
                let bc = edge(a.0, b.0, p) * inv_area;
                if ba < 0.0 || bb < 0.0 || bc < 0.0 {
                    continue;
                }
                let iz = ba * iza + bb * izb + bc * izc;
                let k = y * sw + x;
                if iz > depth[k] {
                    depth[k] = iz;
                    id[k] = t as u32;
                }
            }
        }
    }
    let mut rgb = vec![[0.0f32; 3]; w * h];
    let mut alpha = vec![0.0f32; w * h];
    // Per pixel: the first sample's label and how many samples share it
    // (`u32::MAX` once two labels met).
    let mut label = vec![0u8; w * h];
    let mut same = vec![0u32; w * h];
    let norm = 1.0 / (ss * ss) as f32;
    for y in 0..sh {
        for x in 0..sw {
            let t = id[y * sw + x];
            if t == NONE {
                continue;
            }
            let tri = surface.triangles[t as usize];
            let [a, b, c] = tri.map(|i| proj[i as usize].expect("projected"));
            let p = Vec2::new(x as f32, y as f32);
            let area = edge(a.0, b.0, c.0);
            let l = [
                edge(b.0, c.0, p) / area / a.1,
                edge(c.0, a.0, p) / area / b.1,
                edge(a.0, b.0, p) / area / c.1,
            ];
            let s = 1.0 / (l[0] + l[1] + l[2]);
            let l = l.map(|v| v * s);
            let [i0, i1, i2] = tri.map(|i| i as usize);
            let uv = surface.uvs[i0] * l[0] + surface.uvs[i1] * l[1] + surface.uvs[i2] * l[2];
            let (albedo, ks) = surface.textures.sample(uv, surface.closure);
            let (d0, d1, d2) = (
                surface.diffuse[i0],
                surface.diffuse[i1],
                surface.diffuse[i2],
            );
            let sp = |i: usize| surface.specular[i * surface.stride + surface.offset];
            let (s0, s1, s2) = (sp(i0), sp(i1), sp(i2));
            let o = &mut rgb[(y / ss) * w + x / ss];
            for ch in 0..3 {
                let dif = d0[ch] * l[0] + d1[ch] * l[1] + d2[ch] * l[2];
                let spe = s0[ch] * l[0] + s1[ch] * l[1] + s2[ch] * l[2];
                o[ch] += (albedo[ch] * dif + ks * spe) * norm;
            }
            let px = (y / ss) * w + x / ss;
            alpha[px] += norm;
            let r = surface.textures.region_at(uv);
            if same[px] == 0 {
                label[px] = r;
                same[px] = 1;
            } else if same[px] != u32::MAX {
                same[px] = if label[px] == r {
                    same[px] + 1
                } else {
                    u32::MAX
                };
            }
        }
    }
    let full = (ss * ss) as u32;
    let region = label
        .iter()
        .zip(&same)
        .map(|(&l, &n)| if n == full { l } else { 0 })
        .collect();
    Foreground {
        width: w,
        height: h,
        rgb,
        alpha,
        region,
    }
}
