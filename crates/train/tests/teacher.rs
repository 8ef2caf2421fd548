//! The nl-ts second stage's targets are the teacher's render: at every
//! sampled pixel, [`Teacher::targets`] (the training path: composition,
//! ray-march op, calibration, plate) times the camera gain equals what
//! `eval`'s whole-image renderer (the reference marcher) records for the
//! same model, frame, camera and environment light; and twice the light
//! gives twice the teacher's radiance where nothing saturates.

mod common;

use burn::prelude::*;
use common::{fit, make_dataset, tmp};
use glam::Vec3;
use travatar_core::dataset::Dataset;
use travatar_core::primitives::PrimitiveLayout;
use travatar_core::raymarch::{self, MarchOptions};
use travatar_train::infer::{Renderer, ViewLight, view_direction};
use travatar_train::render::{ImageSample, RenderOptions, SampleOptions, sample_rays};
use travatar_train::run::{RunInfo, TwoStage, open_fitted};
use travatar_train::train::teacher::{Teacher, default_env_dir};

#[test]
fn teacher_targets_are_the_teachers_render_under_the_environment() {
    let data = make_dataset(&tmp("data-teacher"), 2, common::N_LIGHTS, false);
    let run = tmp("run-teacher");
    fit(&data, &run, 3, &["--warmup", "0", "--preview-every", "0"]);
    let info = RunInfo::load(&run).unwrap();
    let ds = Dataset::open(&data).unwrap();
    let stage = TwoStage::new(&run, &default_env_dir()).unwrap();
    assert_eq!(stage.teacher_iteration, 3);
    let device = Device::flex().autodiff();
    let teacher = Teacher::open(&stage, &info, &ds, &device).unwrap();
    assert_eq!(teacher.bank().maps().len(), 8);

    let frame = ds.frames()[1].index;
    let total: f32 = ds.frames()[1].light.iter().sum();
    let light = teacher.bank().scaled(37, total);
    let cam_name = &info.train_cameras[0];
    let cam_index = ds
        .rig()
        .cameras
        .iter()
        .position(|c| &c.name == cam_name)
        .unwrap();
    let cam = &ds.rig().cameras[cam_index];
    let gain = ds.manifest().gain_of(cam_name);
    let image = ds.image(cam_name, frame).unwrap();
    let plate = ds.background(cam_name, frame).unwrap();
    let mut rays = sample_rays(
        &[ImageSample {
            camera: cam,
            camera_index: cam_index,
            image: &image,
            background: Some(&plate),
            gain,
            focus: None,
        }],
        &SampleOptions {
            rays_per_image: 96,
            seed: 5,
            jitter: false,
            focus_fraction: 0.0,
        },
    )
    .unwrap();
    let origin = glam::DVec3::from(info.template.origin).as_vec3();
    for r in rays.rays.iter_mut().flatten() {
        r.origin -= origin;
    }
    let res = info.config.encoder_res;
    let views = info.encoder_input().views(&ds, frame, false).unwrap();
    let dir: Vec3 = view_direction(cam, origin);
    let n = light.len();
    let targets = |scale: f32| {
        teacher.targets(
            Tensor::from_data(TensorData::new(views.clone(), [1, 3, res, res]), &device),
            1,
            Tensor::from_data(
                TensorData::new(light.iter().map(|v| v * scale).collect(), [1, n]),
                &device,
            ),
            Tensor::from_data(TensorData::new(dir.to_array().to_vec(), [1, 3]), &device),
            &rays,
            &RenderOptions::from_avatar(&info.config),
        )
    };
    let got = targets(1.0);
    assert_eq!(got.len(), 96 * 3);
    assert_ne!(
        got, rays.target,
        "the targets are still the captured pixels"
    );

    // The reference: eval's renderer on the same checkpoint.
    let fitted = open_fitted(&run, Some(&data), &Device::flex()).unwrap();
    let template = travatar_core::mesh::load_gltf(&run.join("template.glb")).unwrap();
    let layout = PrimitiveLayout::new(&template, info.config.prim_grid()).unwrap();
    let renderer = Renderer {
        model: &fitted.model,
        layout: &layout,
        origin,
        opts: MarchOptions {
            volradius: info.config.volradius_mm,
            dt: raymarch::DEFAULT_DT,
        },
        encoder_res: res,
        view_frame: info.view_frame,
    };
    let img = renderer
        .render(
            &views,
            ViewLight::Grey(&light),
            cam,
            cam_index,
            gain,
            Some(&plate),
        )
        .unwrap()
        .image;
    let w = cam.width as usize;
    let mut worst = 0f32;
    for (k, &[i, j]) in rays.pixels[0].iter().enumerate() {
        for c in 0..3 {
            let want = img[3 * (j as usize * w + i as usize) + c];
            worst = worst.max((got[3 * k + c] * gain - want).abs());
        }
    }
    assert!(worst < 2e-4, "teacher target vs eval render: worst {worst}");

    // Linear in the light: the avatar's part doubles (the plate does not),
    // so (t(2l) - t(l)) equals the avatar's part under l, which is
    // t(l) - t(0).
    let (twice, dark) = (targets(2.0), targets(0.0));
    let mut worst = 0f32;
    for k in 0..got.len() {
        if twice[k] * gain < 0.99 && dark[k] * gain > 1e-3 {
            worst = worst.max(((twice[k] - got[k]) - (got[k] - dark[k])).abs() * gain);
        }
    }
    assert!(worst < 1e-4, "teacher is not linear in the light: {worst}");
}
