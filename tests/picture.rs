//! One picture, two renderers: a package trained (briefly) on a synthetic
//! capture, one of its held-out test frames rendered by `eval --package`'s
//! own code and by the plugin at the same rig camera, under the frame's
//! environment light (sunset: its light vector's channels differ by 15 %,
//! blue above red above green, so a swap of channels anywhere between the
//! light vector and the screen shows), with
//! the same code, pose and exposure: the two agree on the head to within
//! 1/255 on average.

#[path = "../examples/common/picture.rs"]
mod picture;

use travatar::DecodeBackend;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use travatar_capture::synth::capture::{Options, synthesise};
use travatar_capture::synth::preset::{Preset, SynthConfig, default_env_dir};
use travatar_train::device::TrainDevice;
use travatar_train::export::run::{ExportOptions, export_run};
use travatar_train::expression::{ExpressionOptions, ExpressionSource, fit_expression};
use travatar_train::model::ViewFrame;
use travatar_train::run::{L1Rays, ScheduleKind};
use travatar_train::train::{FitOptions, Variant, fit};

fn fresh(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("picture-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    let _ = std::fs::remove_file(&d);
    d
}

/// A tiny synthetic capture, a 4-iteration fit of it, its expression model
/// and its package.
fn package() -> (PathBuf, PathBuf) {
    let data = fresh("data");
    let mut config = SynthConfig::new(Preset::Tiny, 3, &default_env_dir());
    config.frames = 12;
    synthesise(&config, &data, &Options::default()).unwrap();
    let run = fresh("run");
    fit(&FitOptions {
        data: data.clone(),
        preset: "tiny".into(),
        out: run.clone(),
        iters: 4,
        lr: None,
        weights: Vec::new(),
        warmup: Some(0),
        lr_schedule: ScheduleKind::Cosine,
        lr_decay_iters: None,
        ambient_fade: 0.0,
        ray_focus: 0.8,
        encoder_res: None,
        encoder_crop: None,
        base_scale: None,
        l1_rays: L1Rays::All,
        views_per_frame: None,
        positivity_lights: None,
        view_frame: ViewFrame::Head,
        resume: false,
        teacher: None,
        env_dir: None,
        variant: Variant::Ours,
        seed: 0,
        checkpoint_every: 0,
        preview_every: 0,
        plot_every: 0,
        progress: false,
        vgg: None,
        patch: 0,
        skip_non_finite: false,
        stop: Arc::new(AtomicBool::new(false)),
        device: TrainDevice::Cpu,
    })
    .unwrap();
    fit_expression(&ExpressionOptions {
        run: run.clone(),
        data: data.clone(),
        source: ExpressionSource::Blendshapes,
        camera: None,
        neutral_frames: 30,
        hidden: 32,
        steps: 20,
        lr: 1e-3,
        seed: 0,
        progress: false,
        device: TrainDevice::Cpu,
    })
    .unwrap();
    let pkg = fresh("avatar.travatar");
    export_run(&ExportOptions {
        run,
        data: None,
        out: pkg.clone(),
        bank: 4,
        device: TrainDevice::Cpu,
    })
    .unwrap();
    (pkg, data)
}

#[test]
fn the_plugin_shows_what_eval_renders() {
    let test = "the_plugin_shows_what_eval_renders";
    let env = travatar::runtime::environment().map_err(|e| e.to_string());
    if travatar_ort_testing::require(test, env).is_none() {
        return;
    }
    let (pkg, data) = package();
    let ds = travatar::core::dataset::Dataset::open(&data).unwrap();
    let sunset = ds
        .test_frames()
        .iter()
        .position(|t| t.env == "sunset")
        .expect("the tiny capture has a sunset test frame");
    let l = &ds.test_frames()[sunset].light;
    let total = |v: &[f32]| v.iter().sum::<f32>();
    let sums = [total(&l.r), total(&l.g), total(&l.b)];
    assert!(
        sums[2] > 1.1 * sums[0] && sums[0] > sums[1],
        "sunset's channels differ, so the picture tells them apart: {sums:?}"
    );
    // Decoded on the GPU and through ONNX Runtime: the same picture.
    for decode in [DecodeBackend::Gpu, DecodeBackend::Ort] {
        let p = picture::one_picture(&pkg, &data, sunset, "400001", decode).unwrap();
        assert_eq!((p.env.as_str(), p.camera.as_str()), ("sunset", "400001"));
        assert_eq!(p.truth.len(), p.eval.len());
        let (mean, max) = p.head_difference(&p.plugin, &p.eval);
        let head = p.head_pixels();
        let m = p.head_mean(&p.eval);
        eprintln!(
            "{decode:?}: plugin vs eval on {head} head pixels: mean {:.3}/255, max {:.2}/255; eval's head mean {m:?}",
            mean * 255.0,
            max * 255.0
        );
        assert!(
            head > p.width * p.height / 20,
            "the head covers {head} of {} pixels",
            p.width * p.height
        );
        assert!(m.iter().all(|v| *v > 0.01), "the head is lit: {m:?}");
        assert!(
            m[2] > 1.05 * m[0],
            "the briefly trained head is near grey, so it shows the light's blue: {m:?}"
        );
        assert!(
            mean < 1.0 / 255.0,
            "{decode:?}: plugin vs eval: mean {mean}, max {max}"
        );
    }
}
