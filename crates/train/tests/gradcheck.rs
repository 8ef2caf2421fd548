//! Gradients of a scalar loss through the whole model (encoder, mesh decoder
//! and pose, transform, opacity and appearance decoders, colour calibration,
//! background, KL) against central finite differences, in f64 on the flex
//! backend (this test binary configures the flex device's default float type
//! to f64 before creating any tensor; it has its own process).

use burn::module::Param;
use burn::prelude::*;
use burn::tensor::{Distribution, FloatDType};
use travatar_core::config::{AppearanceVariant, AvatarConfig};
use travatar_train::model::encoder::kl_divergence;
use travatar_train::model::*;

/// Finite-difference step. In f64 the central difference's truncation error
/// is ~h^2 (relative) and its rounding error ~|loss| 1e-16 / h (the loss sums
/// thousands of terms, |loss| ~ 1e2..1e3): measured on this fixture, h = 1e-6
/// leaves relative errors up to 1.3e-5 from rounding, h = 1e-4 at most 4e-8
/// with burn's default weights. With the decoders' He initialisation the
/// loss is larger and the worst error is 2.0e-6 at h = 1e-4 (2.8e-6 at
/// h = 3e-5: rounding), hence [`TOL`].
const STEP: f64 = 1e-4;
/// Allowed `|fd - ad| / max(|fd|, |ad|, 1e-3)`.
const TOL: f64 = 1e-5;

fn f64_device() -> Device {
    let mut device = Device::flex();
    device
        .configure(FloatDType::F64)
        .expect("flex takes f64 as its default float type");
    device.autodiff()
}

struct Fixture {
    inputs: AvatarInputs,
    cams: Tensor<1, Int>,
    /// Fixed random weights of each output in the loss.
    w: Vec<Tensor<3>>,
    w_bg: Tensor<4>,
    size: [usize; 2],
}

fn randn<const D: usize>(shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Normal(0.0, 1.0), device)
}

fn fixture(cfg: &AvatarConfig, b: usize, device: &Device) -> Fixture {
    let (n, v) = (cfg.n_prim, cfg.voxels_per_prim());
    let size = [cfg.image_height, cfg.image_width];
    Fixture {
        inputs: AvatarInputs {
            view_frame: ViewFrame::World,
            views: randn([b, 3, cfg.encoder_res, cfg.encoder_res], device),
            light: LightInput::Grey(Tensor::random(
                [b, cfg.n_lights],
                Distribution::Uniform(0.0, 1.0),
                device,
            )),
            view_dir: randn([b, 3], device),
            eps: Some(randn([b, cfg.z_dim], device)),
        },
        cams: Tensor::from_data(TensorData::new(vec![1i64, 0], [b]), device),
        w: vec![
            randn([b, cfg.n_mesh, 3], device),
            randn([b, 9, n], device),
            randn([b, v, n], device),
            randn([b, v * n, 3], device),
        ],
        w_bg: randn([b, 3, size[0], size[1]], device),
        size,
    }
}

/// A scalar touching every network.
fn loss(model: &AvatarModel, f: &Fixture) -> Tensor<1> {
    let out = model.forward(f.inputs.clone());
    let [b, c, n] = out.rgb.dims();
    // Per-pixel colours of the voxels seen by camera `cams[b]`.
    let rgb = out.rgb.clone().reshape([b, 3, c / 3 * n]).swap_dims(1, 2);
    let rgb = model.calibration.forward(rgb, f.cams.clone());
    let bg = model.background.forward(f.cams.clone(), f.size);
    (out.vertices * f.w[0].clone()).sum()
        + (out.transforms * f.w[1].clone()).sum()
        + (out.opacity * f.w[2].clone()).sum()
        + (rgb * f.w[3].clone()).sum()
        + (bg * f.w_bg.clone()).sum()
        + kl_divergence(out.motion.mu, out.motion.logstd).mul_scalar(100.0)
}

fn scalar(t: Tensor<1>) -> f64 {
    t.into_data().convert::<f64>().try_to_vec::<f64>().unwrap()[0]
}

/// Checks `d loss / d param[index]` for a few flat indices of one parameter.
fn check<const D: usize>(
    model: &AvatarModel,
    f: &Fixture,
    grads: &burn::tensor::Gradients,
    name: &str,
    get: impl Fn(&mut AvatarModel) -> &mut Param<Tensor<D>>,
    indices: &[usize],
) -> usize {
    let mut m = model.clone();
    let param = get(&mut m).clone();
    let shape = param.dims();
    let numel: usize = shape.iter().product();
    let ad = param
        .grad(grads)
        .unwrap_or_else(|| panic!("{name}: no gradient"))
        .into_data()
        .convert::<f64>()
        .try_to_vec::<f64>()
        .unwrap();
    let device = param.device();
    let mut checked = 0;
    for &i in indices {
        let i = i % numel;
        let eval = |delta: f64| {
            let mut m = model.clone();
            let mut onehot = vec![0.0f64; numel];
            onehot[i] = delta;
            let d = Tensor::<D>::from_data(TensorData::new(onehot, shape), &device);
            let slot = get(&mut m);
            *slot = slot.clone().map(|t| t + d);
            scalar(loss(&m, f))
        };
        let fd = (eval(STEP) - eval(-STEP)) / (2.0 * STEP);
        let err = (fd - ad[i]).abs() / fd.abs().max(ad[i].abs()).max(1e-3);
        assert!(
            err < TOL,
            "{name}[{i}]: finite difference {fd:.9e}, autodiff {:.9e} (rel. error {err:.2e})",
            ad[i]
        );
        checked += 1;
    }
    checked
}

fn gradcheck(cfg: &AvatarConfig, device: &Device) -> usize {
    let model = AvatarModelConfig::from_avatar(cfg, 2)
        .unwrap()
        .init(device)
        .with_template(randn([cfg.n_mesh, 3], device).mul_scalar(0.3));
    let f = fixture(cfg, 2, device);
    let l = loss(&model, &f);
    assert!(scalar(l.clone()).is_finite());
    let grads = l.backward();
    let idx = [0usize, 7, 41, 1234567];
    let mut n = 0;
    n += check(
        &model,
        &f,
        &grads,
        "encoder.convs[0].weight",
        |m| &mut m.encoder.convs[0].weight,
        &idx,
    );
    n += check(
        &model,
        &f,
        &grads,
        "encoder.pose.weight",
        |m| &mut m.encoder.pose.weight,
        &idx,
    );
    n += check(
        &model,
        &f,
        &grads,
        "encoder.logstd.weight",
        |m| &mut m.encoder.logstd.weight,
        &idx,
    );
    n += check(
        &model,
        &f,
        &grads,
        "mesh.fc1.weight",
        |m| &mut m.mesh.fc1.weight,
        &idx,
    );
    n += check(
        &model,
        &f,
        &grads,
        "transform.net.fc.weight",
        |m| &mut m.transform.net.fc.weight,
        &idx,
    );
    n += check(
        &model,
        &f,
        &grads,
        "opacity.net.ups[0].conv.weight",
        |m| &mut m.opacity.net.ups[0].conv.weight,
        &idx,
    );
    n += check(
        &model,
        &f,
        &grads,
        "appearance.fc.weight",
        |m| &mut m.appearance.fc.weight,
        &idx,
    );
    n += check(
        &model,
        &f,
        &grads,
        "calibration.gain",
        |m| &mut m.calibration.gain,
        &[0, 1, 2],
    );
    n += check(
        &model,
        &f,
        &grads,
        "background.image",
        |m| &mut m.background.image,
        &idx,
    );
    if model.appearance.is_linear_in_light() {
        n += check(
            &model,
            &f,
            &grads,
            "appearance.light_fc.weight",
            |m| &mut m.appearance.light_fc.as_mut().unwrap().weight,
            &idx,
        );
        n += check(
            &model,
            &f,
            &grads,
            "appearance.light_ups[1].weight",
            |m| &mut m.appearance.light_ups[1].weight,
            &idx,
        );
        n += check(
            &model,
            &f,
            &grads,
            "appearance.ups[0].untied_bias",
            |m| m.appearance.ups[0].untied_bias.as_mut().unwrap(),
            &idx,
        );
    } else {
        n += check(
            &model,
            &f,
            &grads,
            "appearance.ups[1].untied_bias",
            |m| m.appearance.ups[1].untied_bias.as_mut().unwrap(),
            &idx,
        );
    }
    n
}

#[test]
fn gradients_match_finite_differences_f64() {
    let device = f64_device();
    device.seed(11);
    let cfg = AvatarConfig::tiny();
    let n = gradcheck(&cfg, &device);
    assert!(n >= 40);
    let mut nl = AvatarConfig::tiny();
    nl.appearance = AppearanceVariant::Nl;
    gradcheck(&nl, &device);
    // The model really ran in f64.
    let p = AvatarModelConfig::from_avatar(&cfg, 1)
        .unwrap()
        .init(&device);
    assert_eq!(p.mesh.fc1.weight.val().dtype(), burn::tensor::DType::F64);
}
