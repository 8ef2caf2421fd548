//! The tracker's cost per frame on one core, and the latency from a camera
//! frame to an avatar's expression code: a 640x480 frame with the fixture
//! photo (`tests/data/face/astronaut.png` doubled, its top 480 rows, the face
//! about 200 px wide), tracked from the last frame's landmarks (the steady state: no
//! detection), with and without the eye model; then the same frame through
//! to `z` by `tests/data/tiny.travatar`'s expression model (ONNX Runtime),
//! the path `VideoDrive` takes.
//!
//! `cargo bench -p travatar-face --bench track` (needs ONNX Runtime:
//! `ORT_DYLIB_PATH`, or the copy `cargo xtask setup` puts in
//! `target/onnxruntime/`).

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::{Path, PathBuf};
use travatar_core::drive::arkit;
use travatar_core::package::Package;
use travatar_face::{Frame, Tracker, TrackerOptions};
use travatar_runtime::ExpressionModel;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The fixture photo (256x256), doubled, centred across a dark 640x480
/// frame from its top.
fn frame() -> Frame {
    let photo = Frame::open(&root().join("tests/data/face/astronaut.png")).unwrap();
    let pw = photo.width() as usize;
    let (w, h) = (640usize, 480usize);
    let x0 = (w - 2 * pw) / 2;
    let mut rgb = vec![30u8; w * h * 3];
    for y in 0..h {
        for x in 0..2 * pw {
            let s = ((y / 2) * pw + x / 2) * 3;
            let d = (y * w + x0 + x) * 3;
            rgb[d..d + 3].copy_from_slice(&photo.rgb()[s..s + 3]);
        }
    }
    Frame::new(w as u32, h as u32, rgb).unwrap()
}

fn tracker(refine_eyes: bool) -> Tracker {
    let mut t = Tracker::shipped().unwrap_or_else(|e| panic!("the face models: {e}"));
    t.options = TrackerOptions {
        calibration_frames: 1,
        refine_eyes,
        ..TrackerOptions::default()
    };
    t
}

fn bench(c: &mut Criterion) {
    let frame = frame();
    let mut g = c.benchmark_group("track 640x480, one core");
    for (name, refine) in [("with the eye model", true), ("face mesh only", false)] {
        let mut t = tracker(refine);
        t.track(&frame, 0.0).unwrap().expect("the face is found");
        let mut time = 0.0;
        g.bench_function(name, |b| {
            b.iter(|| {
                time += 1.0 / 30.0;
                black_box(t.track(&frame, time).unwrap().unwrap().weights)
            })
        });
    }
    g.finish();

    let package = Package::read(&root().join("tests/data/tiny.travatar")).unwrap();
    let names = &package.manifest.expression.as_ref().unwrap().blendshapes;
    let model = ExpressionModel::new(package.expression.as_ref().unwrap(), &package.manifest, 1)
        .unwrap()
        .unwrap();
    // The package's blendshapes by ARKit name, as the plugin maps them.
    let from: Vec<Option<usize>> = names.iter().map(|n| arkit::index(n)).collect();
    let mut t = tracker(true);
    t.track(&frame, 0.0).unwrap().unwrap();
    let mut time = 0.0;
    c.bench_function(
        "frame to z (track + tiny.travatar's expression model)",
        |b| {
            b.iter(|| {
                time += 1.0 / 30.0;
                let w = t.track(&frame, time).unwrap().unwrap().weights;
                let ordered: Vec<f32> = from.iter().map(|i| i.map_or(0.0, |i| w[i])).collect();
                black_box(model.run(&ordered).unwrap())
            })
        },
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
