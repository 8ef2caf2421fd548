//! Fuzz-style tests of the parsers of outside input, on stable Rust and
//! without a fuzzing crate: a seeded xorshift generator makes arbitrary bytes
//! and structure-aware mutations of a valid input built here (bit flips, byte
//! inserts and deletes, truncation, duplicated chunks, numbers in text
//! formats replaced by huge, negative or NaN values). Every case runs under
//! `catch_unwind`: the test fails on any panic, on a single allocation over
//! `MAX_CASE_ALLOCATION` (a counting global allocator sees every request),
//! and on an error whose message does not name what it read (the file, or the kind of input where the
//! parser is given no file: each target's `names`).
//!
//! `TRAVATAR_FUZZ_CASES=N` runs N cases per parser (default below);
//! `TRAVATAR_FUZZ_SECONDS=S` runs each parser for S seconds instead
//! (`cargo xtask fuzz --seconds S` does that in release).
//! `TRAVATAR_FUZZ_SEED` changes the seed. The table (parser, cases, errors,
//! panics) is printed with `-- --nocapture`. The inputs on which this test
//! found the `gltf` crate panicking are kept in
//! `inputs_the_gltf_crate_panics_on_are_errors`. The main test replaces the
//! panic hook while it runs.

use std::io::{Cursor, Read, Write};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use travatar_core::dataset::{
    Blendshapes, Dataset, DatasetMeta, DatasetWriter, FrameRecord, HeadPose,
};
use travatar_core::drive::{BlendshapeFrame, CsvClip, CsvOptions, LiveLinkPacket, arkit};
use travatar_core::envmap::EnvMap;
use travatar_core::imageio::{self, LinearImage};
use travatar_core::package::{Package, parse_manifest};
use travatar_core::pattern::{Frame, FrameKind, parse_schedule, schedule_to_jsonl};
use travatar_core::rig::{Light, Rig, krt, stage};
use travatar_core::{mesh, scene};

/// Cases per parser when neither variable is set (all parsers together: about
/// 10 s in debug on a quiet 2-core machine, up to 40 s on a busy one).
const DEFAULT_CASES: u64 = 2000;

/// A seeded xorshift64* generator.
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in `0..n` (`n > 0`).
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    fn byte(&mut self) -> u8 {
        self.next() as u8
    }

    fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.byte()).collect()
    }
}

/// Values a number in a text format is replaced by.
const NUMBERS: &[&str] = &[
    "1e309",
    "-1e309",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "-1",
    "-0",
    "0",
    "1e-400",
    "3.4e38",
    "-3.4e39",
    "2147483648",
    "-2147483649",
    "4294967296",
    "18446744073709551616",
    "9223372036854775807",
    "-9223372036854775808",
    "99999999999999999999999999",
    "0.0000000000000000000001",
    "1.",
    ".",
    "-",
    "1e",
    "",
];

/// Interesting 32-bit words for binary formats.
const WORDS: &[u32] = &[
    0,
    1,
    0x7f,
    0x80,
    0xff,
    0xffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0x0001_0000,
    100_000,
    0x7f80_0000, // +inf as f32
    0x7fc0_0000, // NaN as f32
];

/// Bytes a random text case is drawn from.
const TEXT_ALPHABET: &[u8] = b"{}[]\":,.-+eE0123456789 \n\t\r_abcnrtuxyzINFf#/\\";

/// `(start, end)` of the numbers in `b` (a digit run with sign, point and
/// exponent).
fn numbers(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() {
            let mut s = i;
            if s > 0 && b[s - 1] == b'-' {
                s -= 1;
            }
            let mut e = i;
            while e < b.len() && (b[e].is_ascii_digit() || matches!(b[e], b'.' | b'e' | b'E')) {
                e += 1;
            }
            out.push((s, e));
            i = e;
        } else {
            i += 1;
        }
    }
    out
}

/// One mutation of `b` in place.
fn mutate_once(rng: &mut Rng, b: &mut Vec<u8>, text: bool) {
    let len = b.len();
    let op = rng.below(if text { 10 } else { 8 });
    match op {
        _ if len == 0 => {
            let n = 1 + rng.below(16);
            b.extend(rng.bytes(n));
        }
        0 => {
            let i = rng.below(len);
            b[i] ^= 1 << rng.below(8);
        }
        1 => {
            let i = rng.below(len);
            b[i] = [0u8, 0xff, 0x7f, 0x80, 1, b'"', b'\n', b','][rng.below(8)];
        }
        2 => {
            let i = rng.below(len + 1);
            let n = 1 + rng.below(16);
            let ins = rng.bytes(n);
            b.splice(i..i, ins);
        }
        3 => {
            let i = rng.below(len);
            let n = 1 + rng.below((len - i).min(64));
            b.drain(i..i + n);
        }
        4 => b.truncate(rng.below(len)),
        5 => {
            let i = rng.below(len);
            let n = 1 + rng.below((len - i).min(256));
            let chunk = b[i..i + n].to_vec();
            let at = rng.below(len + 1);
            b.splice(at..at, chunk);
        }
        6 | 7 if !text => {
            if len >= 4 {
                let i = rng.below(len - 3);
                let w = WORDS[rng.below(WORDS.len())];
                let w = if rng.below(2) == 0 {
                    w.to_le_bytes()
                } else {
                    w.to_be_bytes()
                };
                b[i..i + 4].copy_from_slice(&w);
            } else {
                b.clear();
            }
        }
        _ => {
            let spans = numbers(b);
            if spans.is_empty() {
                b.truncate(rng.below(len));
                return;
            }
            let (s, e) = spans[rng.below(spans.len())];
            let with = NUMBERS[rng.below(NUMBERS.len())].as_bytes().to_vec();
            b.splice(s..e, with);
        }
    }
}

/// A case for a parser whose valid inputs are `seeds`.
fn make_case(rng: &mut Rng, seeds: &[Vec<u8>], text: bool) -> Vec<u8> {
    match rng.below(10) {
        0 => {
            let n = rng.below(600);
            rng.bytes(n)
        }
        1 if text => {
            let n = rng.below(600);
            (0..n)
                .map(|_| TEXT_ALPHABET[rng.below(TEXT_ALPHABET.len())])
                .collect()
        }
        _ => {
            let mut b = seeds[rng.below(seeds.len())].clone();
            for _ in 0..1 + rng.below(4) {
                mutate_once(rng, &mut b, text);
            }
            b
        }
    }
}

/// What a parser made of a case: `Ok` or the error's message.
type Outcome = Result<(), String>;

/// Makes a case.
type Generator = Box<dyn Fn(&mut Rng) -> Vec<u8>>;

/// Runs a parser on a case.
type Runner = Box<dyn Fn(&[u8]) -> Outcome>;

/// One parser under test.
struct Target {
    name: &'static str,
    /// Makes a case.
    generate: Generator,
    /// Runs the parser on a case.
    run: Runner,
    /// Relative cost: the default run gives it `DEFAULT_CASES / cost` cases.
    cost: u64,
    /// What an error must name (one of these): the file it read, or the
    /// kind of input where the parser is given no file.
    names: &'static [&'static str],
}

fn generic(seeds: Vec<Vec<u8>>, text: bool) -> Generator {
    for s in &seeds {
        assert!(!s.is_empty());
    }
    Box::new(move |rng| make_case(rng, &seeds, text))
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Several readers of one case: an error with an empty message wins, then
/// any success, then the first error.
fn combine<const N: usize>(outcomes: [Outcome; N]) -> Outcome {
    if let Some(e) = outcomes
        .iter()
        .find_map(|o| o.as_ref().err().filter(|m| m.trim().is_empty()))
    {
        return Err(e.clone());
    }
    if outcomes.iter().any(Result::is_ok) {
        return Ok(());
    }
    outcomes.into_iter().find(Result::is_err).unwrap_or(Ok(()))
}

/// An EXR of RGB `rgb` (`w x h`) with `compression`, made with the exr crate.
fn exr_with(w: usize, h: usize, rgb: &[f32], compression: exr::prelude::Compression) -> Vec<u8> {
    use exr::prelude::*;
    let channels = SpecificChannels::rgb(|Vec2(x, y): Vec2<usize>| {
        let i = 3 * (y * w + x);
        (rgb[i], rgb[i + 1], rgb[i + 2])
    });
    let encoding = Encoding {
        compression,
        ..Encoding::default()
    };
    let image = Image::from_encoded_channels((w, h), encoding, channels);
    let mut out = Cursor::new(Vec::new());
    image.write().to_buffered(&mut out).unwrap();
    out.into_inner()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// The folder of this run's files.
fn tmp_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("travatar-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small lat-long map, `w x h`, as RGB floats.
fn map_pixels(w: usize, h: usize) -> Vec<f32> {
    (0..w * h * 3)
        .map(|i| ((i * 7) % 11) as f32 * 0.3 + 0.01)
        .collect()
}

/// Bytes of `image` written by `write` to a temporary `name`.
fn file_bytes(name: &str, write: impl FnOnce(&Path)) -> Vec<u8> {
    let p = tmp_dir().join(name);
    write(&p);
    let b = std::fs::read(&p).unwrap();
    std::fs::remove_file(&p).unwrap();
    b
}

/// Runs `f` on `bytes` written to the temporary file `name`.
fn via_file(name: &str, bytes: &[u8], f: impl FnOnce(&Path) -> Outcome) -> Outcome {
    let p = tmp_dir().join(name);
    std::fs::write(&p, bytes).unwrap();
    f(&p)
}

fn small_rig() -> Rig {
    let mut rig = Rig {
        version: 1,
        units: "mm".into(),
        lights: (0..3)
            .map(|i| Light {
                id: i,
                position: [600.0 * (i as f64 - 1.0), 1000.0, -800.0],
            })
            .collect(),
        cameras: stage::cameras(),
    };
    rig.cameras.truncate(2);
    for c in &mut rig.cameras {
        c.width = 4;
        c.height = 3;
    }
    rig
}

fn envmap_targets() -> Vec<Target> {
    let (w, h) = (16usize, 8usize);
    let rgb = map_pixels(w, h);
    let img = LinearImage::new(w as u32, h as u32, 3, rgb.clone()).unwrap();
    let exr_seeds = vec![
        file_bytes("seed-half.exr", |p| {
            imageio::write_exr(p, &img, false).unwrap()
        }),
        file_bytes("seed-float.exr", |p| {
            imageio::write_exr(p, &img, true).unwrap()
        }),
        exr_with(w, h, &rgb, exr::prelude::Compression::RLE),
        exr_with(w, h, &rgb, exr::prelude::Compression::ZIP16),
        exr_with(w, h, &rgb, exr::prelude::Compression::PIZ),
        exr_with(w, h, &rgb, exr::prelude::Compression::PXR24),
        exr_with(w, h, &rgb, exr::prelude::Compression::B44),
    ];
    let mut hdr_rle = Vec::new();
    let px: Vec<image::Rgb<f32>> = rgb
        .chunks_exact(3)
        .map(|c| image::Rgb([c[0], c[1], c[2]]))
        .collect();
    image::codecs::hdr::HdrEncoder::new(&mut hdr_rle)
        .encode(&px, w, h)
        .unwrap();
    // A flat (not run-length encoded) file of 4 x 2 pixels.
    let mut hdr_flat = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 2 +X 4\n".to_vec();
    for i in 0..8u8 {
        hdr_flat.extend_from_slice(&[100 + i, 50, 20 + i, 128]);
    }
    vec![
        Target {
            name: "envmap .exr (EnvMap::load)",
            generate: generic(exr_seeds, false),
            run: Box::new(|b| via_file("case.exr", b, |p| EnvMap::load(p).map(drop).map_err(err))),
            cost: 1,
            names: &["case.exr"],
        },
        Target {
            name: "envmap .hdr (EnvMap::load)",
            generate: generic(vec![hdr_rle, hdr_flat], false),
            run: Box::new(|b| via_file("case.hdr", b, |p| EnvMap::load(p).map(drop).map_err(err))),
            cost: 1,
            names: &["case.hdr"],
        },
    ]
}

fn image_targets() -> Vec<Target> {
    let rgb = LinearImage::new(5, 4, 3, map_pixels(5, 4)).unwrap();
    let grey = rgb.to_grey();
    let png_seeds = vec![
        file_bytes("seed.png", |p| imageio::write_png16(p, &rgb, 0.5).unwrap()),
        file_bytes("seed-grey.png", |p| {
            imageio::write_png16(p, &grey, 1.0).unwrap()
        }),
        file_bytes("seed-srgb.png", |p| {
            scene::write_png(p, 5, 4, &rgb.data, true).unwrap()
        }),
    ];
    let exr_seeds = vec![
        file_bytes("seed-img.exr", |p| {
            imageio::write_exr(p, &rgb, false).unwrap()
        }),
        file_bytes("seed-grey.exr", |p| {
            imageio::write_exr(p, &grey, true).unwrap()
        }),
    ];
    vec![
        Target {
            name: "image .png (probe, read_image, read_srgb_png)",
            generate: generic(png_seeds, false),
            run: Box::new(|b| {
                via_file("case.png", b, |p| {
                    combine([
                        imageio::probe(p).map(drop).map_err(err),
                        imageio::read_image(p, 1.0).map(drop).map_err(err),
                        imageio::read_srgb_png(p).map(drop).map_err(err),
                    ])
                })
            }),
            cost: 1,
            names: &["case.png"],
        },
        Target {
            name: "image .exr (probe, read_image)",
            generate: generic(exr_seeds, false),
            run: Box::new(|b| {
                via_file("case-img.exr", b, |p| {
                    combine([
                        imageio::probe(p).map(drop).map_err(err),
                        imageio::read_image(p, 1.0).map(drop).map_err(err),
                    ])
                })
            }),
            cost: 1,
            names: &["case-img.exr"],
        },
    ]
}

fn rig_targets() -> Vec<Target> {
    let rig = small_rig();
    let json = serde_json::to_string_pretty(&rig).unwrap().into_bytes();
    let compact = serde_json::to_string(&rig).unwrap().into_bytes();
    let krt_cams: Vec<krt::KrtCamera> = stage::cameras()
        .iter()
        .take(3)
        .map(krt::KrtCamera::from_camera)
        .collect();
    let krt_text = krt::format(&krt_cams).unwrap().into_bytes();
    vec![
        Target {
            name: "rig.json (Rig::from_json)",
            generate: generic(vec![json, compact], true),
            run: Box::new(|b| {
                Rig::from_json(&text(b), Path::new("rig.json"))
                    .map(drop)
                    .map_err(err)
            }),
            cost: 1,
            names: &["rig.json"],
        },
        Target {
            name: "KRT (rig::krt::parse)",
            generate: generic(vec![krt_text], true),
            run: Box::new(|b| {
                krt::parse(&text(b), Path::new("KRT"))
                    .map(drop)
                    .map_err(err)
            }),
            cost: 1,
            names: &["KRT"],
        },
    ]
}

fn dataset_target() -> Target {
    let dir = tmp_dir().join("dataset");
    let _ = std::fs::remove_dir_all(&dir);
    let rig = small_rig();
    let mut w = DatasetWriter::create(&dir, &rig, DatasetMeta::new("fuzz")).unwrap();
    for f in 0..3u64 {
        w.write_frame(FrameRecord {
            index: f,
            time: f as f64 / 30.0,
            segment: "neutral".into(),
            light: vec![1.0, 0.5, 0.25],
            head_pose: Some(HeadPose {
                r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                t: [0.0, 1.5 * f as f64, -2.0],
            }),
        })
        .unwrap();
        for c in &rig.cameras {
            let img = LinearImage::filled(c.width, c.height, 3, 0.25).unwrap();
            w.write_image(&c.name, f, &img).unwrap();
        }
    }
    w.finish().unwrap();
    let frames = dir.join(travatar_core::dataset::layout::FRAMES);
    let seed = std::fs::read(&frames).unwrap();
    Target {
        name: "frames.jsonl (Dataset::open)",
        generate: generic(vec![seed], true),
        run: Box::new(move |b| {
            std::fs::write(&frames, b).unwrap();
            Dataset::open(&dir).map(drop).map_err(err)
        }),
        cost: 1,
        names: &["frames.jsonl"],
    }
}

fn blendshapes_and_schedule_targets() -> Vec<Target> {
    let shapes = Blendshapes {
        names: vec![
            "jawOpen".into(),
            "eyeBlinkLeft".into(),
            "mouthSmileLeft".into(),
        ],
        rows: (0..4u64)
            .map(|f| (f * 2, vec![f as f32 * 0.25, 0.5, 1.0 - f as f32 * 0.1]))
            .collect(),
    };
    let csv = shapes.to_csv().into_bytes();
    let frames = vec![
        Frame::new(0, FrameKind::Full, None, vec![1.0; 4]),
        Frame::new(1, FrameKind::Olat, Some(2), vec![0.0, 0.0, 1.0, 0.0]),
        Frame::new(2, FrameKind::Group, Some(1), vec![0.1, 1.0, 1.0, 0.1]),
        Frame::new(3, FrameKind::Env, None, vec![0.3, 0.2, 0.7, 0.05]),
    ];
    let jsonl = schedule_to_jsonl(&frames).unwrap().into_bytes();
    vec![
        Target {
            name: "blendshapes.csv (Blendshapes::parse)",
            generate: generic(vec![csv], true),
            run: Box::new(|b| {
                Blendshapes::parse(&text(b), Path::new("blendshapes.csv"))
                    .map(drop)
                    .map_err(err)
            }),
            cost: 1,
            names: &["blendshapes.csv"],
        },
        Target {
            name: "schedule.jsonl (pattern::parse_schedule)",
            generate: generic(vec![jsonl], true),
            run: Box::new(|b| {
                parse_schedule(&text(b), Path::new("schedule.jsonl"), 4)
                    .map(drop)
                    .map_err(err)
            }),
            cost: 1,
            names: &["schedule.jsonl"],
        },
    ]
}

fn scene_target() -> Target {
    let scene = scene::demo_head(2, 2, 7).unwrap();
    let seed = scene.to_bytes().unwrap();
    Target {
        name: "scene (Scene::from_bytes)",
        generate: generic(vec![seed], false),
        run: Box::new(|b| {
            scene::Scene::from_bytes(b, Path::new("case.scene"))
                .map(drop)
                .map_err(err)
        }),
        cost: 1,
        names: &["case.scene"],
    }
}

/// The files of a zip, `(name, bytes)` in archive order.
fn unzip(bytes: &[u8]) -> Vec<(String, Vec<u8>)> {
    let mut z = zip::ZipArchive::new(Cursor::new(bytes)).unwrap();
    (0..z.len())
        .map(|i| {
            let mut f = z.by_index(i).unwrap();
            let mut data = Vec::new();
            f.read_to_end(&mut data).unwrap();
            (f.name().to_string(), data)
        })
        .collect()
}

/// A zip of `files`, stored (not deflated) unless `deflate`.
fn zip_of(files: &[(String, Vec<u8>)], deflate: bool) -> Vec<u8> {
    let mut w = zip::ZipWriter::new(Cursor::new(Vec::new()));
    let method = if deflate {
        zip::CompressionMethod::Deflated
    } else {
        zip::CompressionMethod::Stored
    };
    for (name, data) in files {
        let o = zip::write::FileOptions::default().compression_method(method);
        w.start_file(name.as_str(), o).unwrap();
        w.write_all(data).unwrap();
    }
    w.finish().unwrap().into_inner()
}

fn package_targets() -> Vec<Target> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/tiny.travatar");
    let members = unzip(&std::fs::read(p).unwrap());
    // Small stand-ins for the large members keep the cases fast; the
    // reader does not decode the ONNX graphs.
    let small: Vec<(String, Vec<u8>)> = members
        .iter()
        .map(|(n, d)| {
            if n.ends_with(".onnx") {
                (n.clone(), d[..d.len().min(64)].to_vec())
            } else {
                (n.clone(), d.clone())
            }
        })
        .collect();
    let zip_stored = zip_of(&small, false);
    let zip_deflated = zip_of(&small, true);
    let manifest = members
        .iter()
        .find(|(n, _)| n == travatar_core::package::MANIFEST_FILE)
        .unwrap()
        .1
        .clone();
    let seeds = vec![zip_stored, zip_deflated];
    let generate_zip = generic(seeds, false);
    let manifest_seed = vec![manifest.clone()];
    vec![
        Target {
            name: "package zip (Package::from_zip_bytes)",
            generate: Box::new(move |rng| {
                if rng.below(2) == 0 {
                    return generate_zip(rng);
                }
                // A member mutated inside a well-formed zip.
                let mut files = small.clone();
                let i = rng.below(files.len());
                let is_text = files[i].0.ends_with(".json");
                let mut data = std::mem::take(&mut files[i].1);
                for _ in 0..1 + rng.below(3) {
                    mutate_once(rng, &mut data, is_text);
                }
                files[i].1 = data;
                if rng.below(8) == 0 {
                    let j = rng.below(files.len());
                    let dup = files[j].clone();
                    files.push(dup);
                }
                zip_of(&files, false)
            }),
            run: Box::new(|b| {
                match Package::from_zip_bytes(Path::new("case.travatar"), b.to_vec()) {
                    Ok(pkg) => pkg
                        .template_mesh(Path::new("case.travatar"))
                        .map(drop)
                        .map_err(err),
                    Err(e) => Err(err(e)),
                }
            }),
            cost: 1,
            names: &["case.travatar"],
        },
        Target {
            name: "package manifest.json (parse_manifest)",
            generate: generic(manifest_seed, true),
            run: Box::new(|b| parse_manifest(b).map(drop)),
            cost: 1,
            names: &["manifest"],
        },
    ]
}

fn frame(base: f32, time: f64) -> BlendshapeFrame {
    let mut f = BlendshapeFrame {
        time,
        head: Some([0.1, -0.2, 0.05]),
        eyes: Some([[0.01, 0.02, 0.0], [0.03, -0.01, 0.0]]),
        ..BlendshapeFrame::default()
    };
    for (i, w) in f.weights.iter_mut().enumerate() {
        *w = base + i as f32 / 1000.0;
    }
    f
}

fn drive_targets() -> Vec<Target> {
    let mut csv = String::from("Timecode,BlendShapeCount");
    for n in arkit::NAMES
        .iter()
        .chain(&arkit::HEAD_NAMES)
        .chain(arkit::EYE_NAMES.iter().flatten())
    {
        csv.push(',');
        csv.push_str(n);
    }
    csv.push('\n');
    for r in 0..4 {
        csv.push_str(&format!("10:20:30:{r:02}.{}", r * 100));
        csv.push_str(",61");
        for i in 0..52 {
            csv.push_str(&format!(",{}", 0.1 * r as f32 + i as f32 / 1000.0));
        }
        for k in 0..9 {
            csv.push_str(&format!(",{}", 0.01 * (k + 1) as f32));
        }
        csv.push('\n');
    }
    let packets: Vec<Vec<u8>> = [(0.1, 0.5, (60, 1)), (0.7, 12.25, (30000, 1001))]
        .into_iter()
        .map(|(base, t, rate)| {
            LiveLinkPacket::from_frame(&frame(base, t), "iPhone", "9F1E6F7A-0A3B", rate)
                .encode()
                .unwrap()
        })
        .collect();
    vec![
        Target {
            name: "Live Link CSV (CsvClip::parse)",
            generate: generic(vec![csv.into_bytes()], true),
            run: Box::new(|b| {
                CsvClip::parse(&text(b), Path::new("take.csv"), &CsvOptions::default())
                    .map(drop)
                    .map_err(err)
            }),
            cost: 1,
            names: &["take.csv"],
        },
        Target {
            name: "Live Link UDP (LiveLinkPacket::decode)",
            generate: generic(packets, false),
            run: Box::new(|b| LiveLinkPacket::decode(b).map(drop).map_err(err)),
            cost: 1,
            names: &["Live Link", "packet"],
        },
    ]
}

fn gltf_targets() -> Vec<Target> {
    let head = mesh::procedural::head(4, 6);
    let glb = file_bytes("seed.glb", |p| mesh::save_glb(&head, p).unwrap());
    let gltf = file_bytes("seed.gltf", |p| mesh::save_gltf(&head, p).unwrap());
    vec![
        Target {
            name: "glTF .glb (mesh::load_gltf)",
            generate: generic(vec![glb], false),
            run: Box::new(|b| {
                via_file("case.glb", b, |p| mesh::load_gltf(p).map(drop).map_err(err))
            }),
            cost: 1,
            names: &["case.glb"],
        },
        Target {
            name: "glTF .gltf (mesh::load_gltf)",
            generate: generic(vec![gltf], true),
            run: Box::new(|b| {
                via_file("case.gltf", b, |p| {
                    mesh::load_gltf(p).map(drop).map_err(err)
                })
            }),
            cost: 1,
            names: &["case.gltf"],
        },
    ]
}

/// Panic messages caught by the hook, with where they happened.
static PANICS: Mutex<Vec<String>> = Mutex::new(Vec::new());

/// The largest single allocation a case may make: the cases are at most a
/// few MB, so anything near this is sized by a number read from the input.
const MAX_CASE_ALLOCATION: usize = 256 << 20;

/// The test binary's allocator: the system's, recording the largest single
/// request since [`counting::reset`].
#[allow(
    unsafe_code,
    reason = "a global allocator is the only way to see each case's largest allocation; it forwards to System unchanged"
)]
mod counting {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::sync::atomic::{AtomicUsize, Ordering};

    static LARGEST: AtomicUsize = AtomicUsize::new(0);

    /// Forwards to [`System`], noting each request's size.
    pub struct Counting;

    // SAFETY: every call forwards to `System` with the caller's arguments.
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
            // SAFETY: the caller's contract is `System`'s.
            unsafe { System.alloc(layout) }
        }
        unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
            LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
            // SAFETY: as above.
            unsafe { System.alloc_zeroed(layout) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            // SAFETY: as above.
            unsafe { System.dealloc(ptr, layout) }
        }
        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            LARGEST.fetch_max(new_size, Ordering::Relaxed);
            // SAFETY: as above.
            unsafe { System.realloc(ptr, layout, new_size) }
        }
    }

    /// Starts a new measurement.
    pub fn reset() {
        LARGEST.store(0, Ordering::Relaxed);
    }

    /// The largest request since [`reset`] (in any thread of the binary).
    pub fn largest() -> usize {
        LARGEST.load(Ordering::Relaxed)
    }
}

#[global_allocator]
static ALLOCATOR: counting::Counting = counting::Counting;

/// The message and place of the last panic, if the hook saw one.
fn take_panic() -> Option<String> {
    PANICS.lock().unwrap().pop()
}

fn env_u64(name: &str) -> Option<u64> {
    std::env::var(name).ok().map(|v| {
        v.trim()
            .parse()
            .unwrap_or_else(|_| panic!("{name}={v:?} is not a whole number"))
    })
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Per parser: cases, errors, panics, slowest case.
struct Row {
    name: &'static str,
    cases: u64,
    errors: u64,
    panics: u64,
    slowest: Duration,
    total: Duration,
    largest_allocation: usize,
}

#[test]
fn parsers_survive_arbitrary_and_mutated_input() {
    let cases = env_u64("TRAVATAR_FUZZ_CASES");
    let seconds = env_u64("TRAVATAR_FUZZ_SECONDS");
    let seed = env_u64("TRAVATAR_FUZZ_SEED").unwrap_or(0x7_2A7A_7A12);

    let mut targets = Vec::new();
    targets.extend(envmap_targets());
    targets.extend(image_targets());
    targets.extend(rig_targets());
    targets.push(dataset_target());
    targets.extend(blendshapes_and_schedule_targets());
    targets.push(scene_target());
    targets.extend(package_targets());
    targets.extend(drive_targets());
    targets.extend(gltf_targets());

    let previous_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        let msg = if let Some(s) = info.payload().downcast_ref::<&str>() {
            (*s).to_string()
        } else if let Some(s) = info.payload().downcast_ref::<String>() {
            s.clone()
        } else {
            "(non-string payload)".to_string()
        };
        let at = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        PANICS.lock().unwrap().push(format!("{msg}{at}"));
    }));

    let started = Instant::now();
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    for t in &targets {
        // Seeded by the name, so that adding a parser leaves the others' cases.
        let name_hash = t.name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
        });
        let mut rng = Rng::new(seed ^ name_hash);
        let budget = seconds.map(Duration::from_secs);
        let n = cases.unwrap_or((DEFAULT_CASES / t.cost).max(1));
        let t0 = Instant::now();
        let mut row = Row {
            name: t.name,
            cases: 0,
            errors: 0,
            panics: 0,
            slowest: Duration::ZERO,
            total: Duration::ZERO,
            largest_allocation: 0,
        };
        loop {
            match budget {
                Some(b) if t0.elapsed() >= b => break,
                None if row.cases >= n => break,
                _ => {}
            }
            let case = (t.generate)(&mut rng);
            let c0 = Instant::now();
            counting::reset();
            let outcome = catch_unwind(AssertUnwindSafe(|| (t.run)(&case)));
            let largest = counting::largest();
            row.slowest = row.slowest.max(c0.elapsed());
            row.largest_allocation = row.largest_allocation.max(largest);
            if largest > MAX_CASE_ALLOCATION && failures.len() < 20 {
                failures.push(format!(
                    "{}: case {} allocated {largest} bytes at once (at most {MAX_CASE_ALLOCATION}); input ({} bytes): {}",
                    t.name,
                    row.cases + 1,
                    case.len(),
                    hex(&case[..case.len().min(64)])
                ));
            }
            row.cases += 1;
            match outcome {
                Ok(Ok(())) => {}
                Ok(Err(msg)) => {
                    row.errors += 1;
                    let named = t.names.iter().any(|n| msg.contains(n));
                    if (msg.trim().is_empty() || !named) && failures.len() < 20 {
                        failures.push(format!(
                            "{}: case {} gave an error that does not name {:?}: {msg:?}; input ({} bytes): {}",
                            t.name,
                            row.cases,
                            t.names,
                            case.len(),
                            hex(&case[..case.len().min(64)])
                        ));
                    }
                }
                Err(_) => {
                    row.panics += 1;
                    let msg = take_panic().unwrap_or_else(|| "(no message)".into());
                    if failures.len() < 20 {
                        failures.push(format!(
                            "{}: case {} panicked: {msg}; input ({} bytes): {}",
                            t.name,
                            row.cases,
                            case.len(),
                            hex(&case[..case.len().min(4096)])
                        ));
                    }
                }
            }
        }
        row.total = t0.elapsed();
        rows.push(row);
    }
    std::panic::set_hook(previous_hook);
    let _ = std::fs::remove_dir_all(tmp_dir());

    println!(
        "\n{:<48} {:>8} {:>8} {:>7} {:>12} {:>8} {:>12}",
        "parser", "cases", "errors", "panics", "slowest (ms)", "time (s)", "largest (MB)"
    );
    for r in &rows {
        println!(
            "{:<48} {:>8} {:>8} {:>7} {:>12.1} {:>8.2} {:>12.1}",
            r.name,
            r.cases,
            r.errors,
            r.panics,
            r.slowest.as_secs_f64() * 1e3,
            r.total.as_secs_f64(),
            r.largest_allocation as f64 / 1e6
        );
    }
    let total: u64 = rows.iter().map(|r| r.cases).sum();
    let panics: u64 = rows.iter().map(|r| r.panics).sum();
    println!(
        "{total} cases, {panics} panics, {:.1} s (seed {seed:#x})",
        started.elapsed().as_secs_f64()
    );
    assert!(
        failures.is_empty(),
        "{} failing cases (seed {seed:#x}):\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// The smallest inputs this test found the `gltf` crate (1.4.1) panicking
/// on (index out of bounds, `unreachable!`, integer overflow): each is now
/// an error of `mesh::load_gltf`'s structure checks, naming the field.
#[test]
fn inputs_the_gltf_crate_panics_on_are_errors() {
    let dir = std::env::temp_dir().join(format!("travatar-fuzz-known-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let gltf =
        br#"{"asset":{"version":"2.0"},"meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}]}"#;
    let mut glb = b"glTF".to_vec();
    glb.extend_from_slice(&2u32.to_le_bytes());
    glb.extend_from_slice(&1u32.to_le_bytes());
    glb.extend_from_slice(&[0; 8]);
    // The template of `mesh::save_gltf` with its first accessor's count 0.
    let p = dir.join("seed.gltf");
    mesh::save_gltf(&mesh::procedural::head(4, 6), &p).unwrap();
    let seed = std::fs::read_to_string(&p).unwrap();
    let at = seed.find("\"count\": ").unwrap() + "\"count\": ".len();
    let end = at + seed[at..].find(|c: char| !c.is_ascii_digit()).unwrap();
    let empty = format!("{}0{}", &seed[..at], &seed[end..]).into_bytes();
    // The same template with float indices (componentType 5126, not 5125).
    let float_indices = seed.replacen("5125", "5126", 1).into_bytes();
    let mut panicked = Vec::new();
    for (name, bytes) in [
        ("known.gltf", &gltf[..]),
        ("known.glb", &glb[..]),
        ("known-count-0.gltf", &empty[..]),
        ("known-float-indices.gltf", &float_indices[..]),
    ] {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        match catch_unwind(|| mesh::load_gltf(&p).map(drop)) {
            Err(_) => panicked.push(name),
            Ok(Ok(())) => panic!("{name} loads"),
            Ok(Err(e)) => eprintln!("{name}: {e}"),
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        panicked.is_empty(),
        "mesh::load_gltf panics on {panicked:?}"
    );
}
