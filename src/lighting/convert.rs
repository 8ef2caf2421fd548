//! Engine-side conversions of lighting sources to light vectors: Bevy
//! images (lat-long maps and cubemaps) to [`EnvMap`]s, cubemap directions,
//! a lat-long map to a cubemap (for skyboxes), and the automatic exposure.
//!
//! Bevy samples cubemaps with the world direction's z negated (its
//! `skybox.wgsl` looks up `d * (1, 1, -1)`), so the texel whose standard
//! (wgpu/Vulkan) lookup vector is `c` shows the world direction
//! `(c.x, c.y, -c.z)`: [`cube_texel_direction`] returns that world
//! direction, and [`equirect_to_cube`] fills each texel with the map's
//! radiance in it, so a skybox made from a map shows the map as
//! [`travatar_core::envmap`] reads it.

use bevy::asset::RenderAssetUsages;
use bevy::image::Image;
use bevy::math::DVec3;
use bevy::render::render_resource::{
    Extent3d, TextureDimension, TextureFormat, TextureViewDescriptor, TextureViewDimension,
};
use travatar_core::envmap::direction::{direction_uv, pixel_direction};
use travatar_core::envmap::{EnvMap, LightVector};

/// Cube faces in wgpu's layer order.
pub const CUBE_FACES: usize = 6;

/// The world direction (unit) of texel `(i, j)` (row `j` from the top) of
/// face `face` (`+x, -x, +y, -y, +z, -z` lookup faces) of a cubemap with
/// `size x size` faces, as Bevy's skybox shows it.
pub fn cube_texel_direction(face: usize, i: usize, j: usize, size: usize) -> DVec3 {
    let s = 2.0 * (i as f64 + 0.5) / size as f64 - 1.0;
    let t = 2.0 * (j as f64 + 0.5) / size as f64 - 1.0;
    // The lookup vector of the texel (wgpu / Vulkan / D3D cube layout).
    let c = match face {
        0 => DVec3::new(1.0, -t, -s),
        1 => DVec3::new(-1.0, -t, s),
        2 => DVec3::new(s, 1.0, t),
        3 => DVec3::new(s, -1.0, -t),
        4 => DVec3::new(s, -t, 1.0),
        _ => DVec3::new(-s, -t, -1.0),
    };
    DVec3::new(c.x, c.y, -c.z).normalize()
}

/// The face and texel of a cubemap holding world direction `d` (the inverse
/// of [`cube_texel_direction`], to the nearest texel).
pub fn cube_texel_of(d: DVec3, size: usize) -> (usize, usize, usize) {
    let c = DVec3::new(d.x, d.y, -d.z);
    let a = c.abs();
    let (face, s, t) = if a.x >= a.y && a.x >= a.z {
        if c.x > 0.0 {
            (0, -c.z / a.x, -c.y / a.x)
        } else {
            (1, c.z / a.x, -c.y / a.x)
        }
    } else if a.y >= a.z {
        if c.y > 0.0 {
            (2, c.x / a.y, c.z / a.y)
        } else {
            (3, c.x / a.y, -c.z / a.y)
        }
    } else if c.z > 0.0 {
        (4, c.x / a.z, -c.y / a.z)
    } else {
        (5, -c.x / a.z, -c.y / a.z)
    };
    let px = |v: f64| ((((v + 1.0) * 0.5) * size as f64) as usize).min(size - 1);
    (face, px(s), px(t))
}

/// Bilinear radiance of `map` in world direction `d` (wrapping in
/// longitude, clamped at the poles).
pub fn sample_equirect(map: &EnvMap, d: DVec3) -> [f32; 3] {
    let (u, v) = direction_uv(d);
    let (w, h) = (map.width, map.height);
    let x = u * w as f64 - 0.5;
    let y = (v * h as f64 - 0.5).clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
    let xi = |k: f64| (k.rem_euclid(w as f64) as usize).min(w - 1);
    let (xa, xb) = (xi(x0), xi(x0 + 1.0));
    let (ya, yb) = (y0 as usize, (y0 as usize + 1).min(h - 1));
    let at = |i: usize, j: usize, c: usize| map.rgb[3 * (j * w + i) + c];
    std::array::from_fn(|c| {
        let top = at(xa, ya, c) * (1.0 - fx) + at(xb, ya, c) * fx;
        let bottom = at(xa, yb, c) * (1.0 - fx) + at(xb, yb, c) * fx;
        top * (1.0 - fy) + bottom * fy
    })
}

/// A cubemap image (`Rgba16Float`, 6 layers, a cube view) of the lat-long
/// `map`, `size x size` per face, kept on the CPU as well (so that
/// [`image_to_envmap`] can read it back): what Bevy's `Skybox` and
/// `EnvironmentMapLight` take.
pub fn equirect_to_cube(map: &EnvMap, size: usize) -> Image {
    let size = size.max(1);
    let mut data = Vec::with_capacity(CUBE_FACES * size * size * 8);
    for face in 0..CUBE_FACES {
        for j in 0..size {
            for i in 0..size {
                let rgb = sample_equirect(map, cube_texel_direction(face, i, j, size));
                for v in [rgb[0], rgb[1], rgb[2], 1.0] {
                    data.extend_from_slice(&half::f16::from_f32(v).to_le_bytes());
                }
            }
        }
    }
    let mut image = Image::new(
        Extent3d {
            width: size as u32,
            height: size as u32,
            depth_or_array_layers: CUBE_FACES as u32,
        },
        TextureDimension::D2,
        data,
        TextureFormat::Rgba16Float,
        RenderAssetUsages::default(),
    );
    image.texture_view_descriptor = Some(TextureViewDescriptor {
        dimension: Some(TextureViewDimension::Cube),
        ..Default::default()
    });
    image
}

/// An image's pixel as linear RGB.
fn texel(image: &Image, i: usize, j: usize, layer: Option<usize>) -> Result<[f32; 3], String> {
    let c = match layer {
        None => image.get_color_at(i as u32, j as u32),
        Some(l) => image.get_color_at_3d(i as u32, j as u32, l as u32),
    }
    .map_err(|e| format!("cannot read pixel ({i}, {j}): {e}"))?
    .to_linear();
    Ok([c.red, c.green, c.blue])
}

/// The lat-long map of a Bevy image: a 2D image is read as a lat-long map
/// (the project's convention); a cubemap (6 square layers) is resampled
/// into a `4 size x 2 size` lat-long map (at most 1024 wide) by nearest
/// texel. The image's data must be on the CPU (`RenderAssetUsages::MAIN_WORLD`,
/// the default for loaded images); `what` names it in messages.
pub fn image_to_envmap(image: &Image, what: &str) -> Result<EnvMap, String> {
    if image.data.is_none() {
        return Err(format!(
            "{what}: the image's pixels are not kept on the CPU (give it \
             RenderAssetUsages::MAIN_WORLD to light avatars with it)"
        ));
    }
    let size = image.texture_descriptor.size;
    let (w, h, layers) = (
        size.width as usize,
        size.height as usize,
        size.depth_or_array_layers as usize,
    );
    let fail = |e: String| format!("{what}: {e}");
    let (mw, mh, rgb) = if layers == CUBE_FACES && w == h {
        let mw = (4 * w).clamp(16, 1024);
        let mh = mw / 2;
        let mut rgb = Vec::with_capacity(3 * mw * mh);
        for j in 0..mh {
            for i in 0..mw {
                let (f, x, y) = cube_texel_of(pixel_direction(i, j, mw, mh), w);
                rgb.extend(texel(image, x, y, Some(f)).map_err(fail)?);
            }
        }
        (mw, mh, rgb)
    } else if layers == 1 {
        let mut rgb = Vec::with_capacity(3 * w * h);
        for j in 0..h {
            for i in 0..w {
                rgb.extend(texel(image, i, j, None).map_err(fail)?);
            }
        }
        (w, h, rgb)
    } else {
        return Err(format!(
            "{what}: a {w}x{h} image with {layers} layers is neither a lat-long map (1 layer) \
             nor a cubemap (6 square layers)"
        ));
    };
    EnvMap::from_rgb(mw, mh, rgb, what)
        .map(|(m, _)| m)
        .map_err(|e| e.to_string())
}

/// The factor of the automatic exposure: the package's `mean_sum` (the
/// training frames' mean total light) over the light vector's total (the
/// mean of its three channels' sums), so the environment lights the avatar
/// about as brightly as the average training frame; the same factor for
/// every channel. `1` for a black vector.
pub fn auto_exposure_gain(light: &LightVector, mean_sum: f32) -> f32 {
    let total: f64 = (0..3)
        .map(|c| light.channel(c).iter().map(|&v| v as f64).sum::<f64>())
        .sum::<f64>()
        / 3.0;
    if total > 0.0 && total.is_finite() && mean_sum.is_finite() && mean_sum > 0.0 {
        (mean_sum as f64 / total) as f32
    } else {
        1.0
    }
}

/// `light` times `gain`, every channel.
pub fn scaled(light: &LightVector, gain: f32) -> LightVector {
    let s = |v: &[f32]| v.iter().map(|x| x * gain).collect();
    LightVector {
        r: s(&light.r),
        g: s(&light.g),
        b: s(&light.b),
    }
}
