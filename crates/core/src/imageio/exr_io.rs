//! OpenEXR images of linear radiance: channels `R`, `G`, `B` or `Y` (grey).

use super::LinearImage;
use crate::{Error, Result, io};
use exr::prelude::{
    AnyChannel, AnyChannels, Encoding, FlatSamples, Image, Layer, LayerAttributes, ReadChannels,
    ReadLayers, SmallVec, WritableImage, f16,
};
use std::path::Path;

/// Writes `image` as an OpenEXR file (lossless ZIP-style compression),
/// atomically: `R`, `G`, `B` channels, or one `Y` channel for grey; samples as
/// 32-bit floats when `float` is true, else as half floats.
pub fn write_exr(path: &Path, image: &LinearImage, float: bool) -> Result<()> {
    image
        .validate()
        .map_err(|m| Error::invalid(format!("refusing to write {}: {m}", path.display())))?;
    let c = image.channels as usize;
    let names: &[&str] = if c == 1 { &["Y"] } else { &["R", "G", "B"] };
    let mut list: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for (k, name) in names.iter().enumerate() {
        let plane = image.data.iter().skip(k).step_by(c).copied();
        let samples = if float {
            FlatSamples::F32(plane.collect())
        } else {
            FlatSamples::F16(plane.map(f16::from_f32).collect())
        };
        list.push(AnyChannel::new(*name, samples));
    }
    let layer = Layer::new(
        (image.width as usize, image.height as usize),
        LayerAttributes::default(),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(list),
    );
    let mut out = std::io::Cursor::new(Vec::new());
    Image::from_layer(layer)
        .write()
        .to_buffered(&mut out)
        .map_err(|e| Error::invalid(format!("{}: cannot encode OpenEXR: {e}", path.display())))?;
    io::write_atomic(path, out.get_ref())
}

/// Reads an OpenEXR file's first layer: `R`, `G`, `B` (RGB) or `Y` (grey),
/// half, float or integer samples, as linear radiance. The data window is
/// checked against [`super::MAX_IMAGE_SIDE`] and [`super::MAX_IMAGE_PIXELS`]
/// before the pixels are read.
pub fn read_exr(path: &Path) -> Result<LinearImage> {
    let bytes = io::read(path)?;
    let meta = exr::meta::MetaData::read_from_buffered(std::io::Cursor::new(&bytes), false)
        .map_err(|e| Error::format(path, format!("not a readable OpenEXR file: {e}")))?;
    for (k, h) in meta.headers.iter().enumerate() {
        super::check_image_size(
            path,
            &format!("dataWindow of part {k}"),
            h.layer_size.width() as u64,
            h.layer_size.height() as u64,
        )?;
    }
    let image = exr::prelude::read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_buffered(std::io::Cursor::new(bytes))
        .map_err(|e| Error::format(path, format!("not a readable OpenEXR file: {e}")))?;
    let layer = image.layer_data;
    let (w, h) = (layer.size.width(), layer.size.height());
    let find = |name: &str| {
        layer
            .channel_data
            .list
            .iter()
            .find(|c| c.name.to_string() == name)
    };
    let planes: Vec<&AnyChannel<FlatSamples>> = match (find("R"), find("G"), find("B")) {
        (Some(r), Some(g), Some(b)) => vec![r, g, b],
        _ => match find("Y") {
            Some(y) => vec![y],
            None => {
                let names: Vec<String> = layer
                    .channel_data
                    .list
                    .iter()
                    .map(|c| c.name.to_string())
                    .collect();
                return Err(Error::format(
                    path,
                    format!("OpenEXR channels {names:?}: expected R, G, B (colour) or Y (grey)"),
                ));
            }
        },
    };
    let c = planes.len();
    let mut data = vec![0.0f32; w * h * c];
    for (k, plane) in planes.iter().enumerate() {
        let values: Vec<f32> = match &plane.sample_data {
            FlatSamples::F16(v) => v.iter().map(|x| x.to_f32()).collect(),
            FlatSamples::F32(v) => v.clone(),
            FlatSamples::U32(v) => v.iter().map(|&x| x as f32).collect(),
        };
        for (d, v) in data.iter_mut().skip(k).step_by(c).zip(values) {
            *d = v;
        }
    }
    let (w, h) = (
        u32::try_from(w).map_err(|_| Error::format(path, "image is too wide"))?,
        u32::try_from(h).map_err(|_| Error::format(path, "image is too high"))?,
    );
    LinearImage::new(w, h, c as u8, data).map_err(|e| Error::format(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trips_half_and_float_grey_and_rgb() {
        let dir = std::env::temp_dir().join(format!("travatar-exr-{}", std::process::id()));
        let p = dir.join("a.exr");
        let rgb = LinearImage::new(3, 2, 3, (0..18).map(|i| i as f32 * 0.37).collect()).unwrap();
        write_exr(&p, &rgb, true).unwrap();
        assert_eq!(read_exr(&p).unwrap(), rgb);
        write_exr(&p, &rgb, false).unwrap();
        let back = read_exr(&p).unwrap();
        for (a, b) in back.data.iter().zip(&rgb.data) {
            assert!((a - b).abs() <= b.abs() * 1e-3, "{a} vs {b}");
        }
        let grey = LinearImage::new(2, 2, 1, vec![0.5, 1.5, 100.0, 0.0]).unwrap();
        write_exr(&p, &grey, false).unwrap();
        assert_eq!(read_exr(&p).unwrap(), grey);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
