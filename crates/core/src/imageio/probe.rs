//! Header-only image checks: the size, channels and sample type of a PNG
//! (from its IHDR chunk, 33 bytes) or an OpenEXR file (from its header),
//! without decoding pixels.

use super::lower_extension;
use crate::{Error, Result};
use std::io::Read;
use std::path::Path;

/// How a file stores its samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleKind {
    /// 8-bit integers (PNG).
    U8,
    /// 16-bit integers (PNG).
    U16,
    /// Fewer than 8 bits per sample, or palette indices (PNG).
    Packed,
    /// Half floats (EXR).
    F16,
    /// 32-bit floats (EXR).
    F32,
    /// 32-bit unsigned integers (EXR).
    U32,
}

/// What a header says about an image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageInfo {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Colour channels: 1 (grey) or 3 (RGB); alpha is not counted.
    pub channels: u8,
    /// True when the file also stores alpha.
    pub alpha: bool,
    /// Sample type (of the colour channels).
    pub sample: SampleKind,
}

/// Reads the header of a `.png` or `.exr` file.
pub fn probe(path: &Path) -> Result<ImageInfo> {
    match lower_extension(path).as_deref() {
        Some("png") => probe_png(path),
        Some("exr") => probe_exr(path),
        _ => Err(Error::format(
            path,
            "unknown image type: expected a .png or an .exr",
        )),
    }
}

fn probe_png(path: &Path) -> Result<ImageInfo> {
    let mut head = [0u8; 33];
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    f.read_exact(&mut head)
        .map_err(|_| Error::format(path, "not a PNG file (too short for a PNG header)"))?;
    if head[..8] != [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'] || &head[12..16] != b"IHDR"
    {
        return Err(Error::format(
            path,
            "not a PNG file (no PNG signature and IHDR)",
        ));
    }
    let be = |i: usize| u32::from_be_bytes([head[i], head[i + 1], head[i + 2], head[i + 3]]);
    let (width, height, depth, colour) = (be(16), be(20), head[24], head[25]);
    let (channels, alpha) = match colour {
        0 => (1, false),
        2 => (3, false),
        3 => (3, false),
        4 => (1, true),
        6 => (3, true),
        c => {
            return Err(Error::format(
                path,
                format!("PNG colour type {c} is invalid"),
            ));
        }
    };
    let sample = match (colour, depth) {
        (3, _) => SampleKind::Packed,
        (_, 8) => SampleKind::U8,
        (_, 16) => SampleKind::U16,
        _ => SampleKind::Packed,
    };
    if width == 0 || height == 0 {
        return Err(Error::format(
            path,
            format!("PNG size {width}x{height} has no pixels"),
        ));
    }
    Ok(ImageInfo {
        width,
        height,
        channels,
        alpha,
        sample,
    })
}

fn probe_exr(path: &Path) -> Result<ImageInfo> {
    use exr::meta::attribute::SampleType;
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let meta = exr::meta::MetaData::read_from_buffered(std::io::BufReader::new(f), false)
        .map_err(|e| Error::format(path, format!("not a readable OpenEXR file: {e}")))?;
    let header = meta
        .headers
        .first()
        .ok_or_else(|| Error::format(path, "OpenEXR file has no image part"))?;
    let list = &header.channels.list;
    let find = |n: &str| list.iter().find(|c| c.name.to_string() == n);
    let (channels, first) = match (find("R"), find("G"), find("B"), find("Y")) {
        (Some(r), Some(_), Some(_), _) => (3, r),
        (_, _, _, Some(y)) => (1, y),
        _ => {
            let names: Vec<String> = list.iter().map(|c| c.name.to_string()).collect();
            return Err(Error::format(
                path,
                format!("OpenEXR channels {names:?}: expected R, G, B (colour) or Y (grey)"),
            ));
        }
    };
    let sample = match first.sample_type {
        SampleType::F16 => SampleKind::F16,
        SampleType::F32 => SampleKind::F32,
        SampleType::U32 => SampleKind::U32,
    };
    let size = header.layer_size;
    let dim = |v: usize| u32::try_from(v).map_err(|_| Error::format(path, "image is too large"));
    Ok(ImageInfo {
        width: dim(size.width())?,
        height: dim(size.height())?,
        channels,
        alpha: find("A").is_some(),
        sample,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imageio::{LinearImage, write_exr, write_png16};

    #[test]
    fn probe_reads_sizes_and_kinds() {
        let dir = std::env::temp_dir().join(format!("travatar-probe-{}", std::process::id()));
        let img = LinearImage::filled(5, 3, 3, 0.5).unwrap();
        write_png16(&dir.join("a.png"), &img, 1.0).unwrap();
        let i = probe(&dir.join("a.png")).unwrap();
        assert_eq!((i.width, i.height, i.channels, i.alpha), (5, 3, 3, false));
        assert_eq!(i.sample, SampleKind::U16);
        write_exr(&dir.join("g.exr"), &img.to_grey(), false).unwrap();
        let i = probe(&dir.join("g.exr")).unwrap();
        assert_eq!((i.width, i.height, i.channels), (5, 3, 1));
        assert_eq!(i.sample, SampleKind::F16);
        std::fs::write(dir.join("bad.png"), b"hello").unwrap();
        let e = probe(&dir.join("bad.png")).unwrap_err().to_string();
        assert!(e.contains("bad.png") && e.contains("not a PNG"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
