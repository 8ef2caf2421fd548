//! Preview images: for the first frame, up to three views (the held-out
//! cameras first, then the encoder's front camera and further training
//! cameras), each a row of ground truth | render | error (|difference| x 4),
//! in sRGB, written to `RUN/preview/iter_NNNNNNN.png`. Renders come from the
//! decoded primitives through the reference marcher ([`crate::infer::Renderer`]).

use std::path::Path;

use anyhow::Result;
use burn::module::Module;
use travatar_core::dataset::Dataset;
use travatar_core::mesh::Mesh;
use travatar_core::primitives::PrimitiveLayout;
use travatar_core::raymarch::{DEFAULT_DT, MarchOptions};
use travatar_core::scene::linear_to_srgb;

use crate::infer::{Renderer, ViewLight, plate, target_units};
use crate::model::AvatarModel;
use crate::run::{RunInfo, files};

/// The cameras of the preview.
pub fn preview_cameras(info: &RunInfo) -> Vec<String> {
    let mut v: Vec<String> = info.held_out_cameras.iter().take(1).cloned().collect();
    for c in std::iter::once(&info.encoder_cameras[0]).chain(&info.train_cameras) {
        if v.len() >= 3 {
            break;
        }
        if !v.contains(c) {
            v.push(c.clone());
        }
    }
    v
}

/// Writes the preview of iteration `it`; returns its path.
pub fn write(
    run: &Path,
    it: u64,
    model: &AvatarModel,
    info: &RunInfo,
    template: &Mesh,
    ds: &Dataset,
) -> Result<std::path::PathBuf> {
    let model = model.valid();
    let layout = PrimitiveLayout::new(template, info.config.prim_grid())?;
    let r = Renderer {
        model: &model,
        layout: &layout,
        origin: glam::DVec3::from(info.template.origin).as_vec3(),
        opts: MarchOptions {
            volradius: info.config.volradius_mm,
            dt: DEFAULT_DT,
        },
        encoder_res: info.config.encoder_res,
        view_frame: info.view_frame,
    };
    let frame = &ds.frames()[0];
    let views = info.encoder_input().views(ds, frame.index, false)?;
    let mut rows: Vec<(usize, usize, Vec<u8>)> = Vec::new();
    for name in preview_cameras(info) {
        let ci = ds
            .rig()
            .cameras
            .iter()
            .position(|c| c.name == name)
            .unwrap();
        let cam = &ds.rig().cameras[ci];
        let gain = ds.manifest().gain_of(&name);
        let bg = plate(ds, &name, frame.index, false)?;
        let pred = r
            .render(
                &views,
                ViewLight::Grey(&frame.light),
                cam,
                ci,
                gain,
                bg.as_deref(),
            )?
            .image;
        let gt = target_units(&*ds.image(&name, frame.index)?, gain);
        let (w, h) = (cam.width as usize, cam.height as usize);
        let mut row = vec![0u8; 3 * w * 3 * h];
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    let k = 3 * (y * w + x) + c;
                    let vals = [gt[k], pred[k], ((gt[k] - pred[k]).abs() * 4.0).min(1.0)];
                    for (panel, v) in vals.iter().enumerate() {
                        row[3 * (y * 3 * w + panel * w + x) + c] =
                            (linear_to_srgb(*v) * 255.0).round() as u8;
                    }
                }
            }
        }
        rows.push((3 * w, h, row));
    }
    let width = rows.iter().map(|r| r.0).max().unwrap_or(1);
    let height: usize = rows.iter().map(|r| r.1).sum::<usize>().max(1);
    let mut img = image::RgbImage::new(width as u32, height as u32);
    let mut y0 = 0;
    for (w, h, px) in &rows {
        for y in 0..*h {
            for x in 0..*w {
                let k = 3 * (y * w + x);
                img.put_pixel(
                    x as u32,
                    (y0 + y) as u32,
                    image::Rgb([px[k], px[k + 1], px[k + 2]]),
                );
            }
        }
        y0 += h;
    }
    let path = run.join(files::PREVIEW).join(format!("iter_{it:07}.png"));
    let mut bytes = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageRgb8(img).write_to(&mut bytes, image::ImageFormat::Png)?;
    travatar_core::io::write_atomic(&path, &bytes.into_inner())?;
    Ok(path)
}
