//! The L1 photometric loss (the paper's MAE `L_1`) on sampled rays, with
//! monochrome cameras compared in grey (paper section 4.4: "for monochrome
//! cameras, the rendered images are explicitly converted to grayscale before
//! calculating loss functions"), and the clipping of rendered values the
//! paper applies before every image loss.
//!
//! Grey is the Rec. 709 luma of linear RGB, [`LUMA_WEIGHTS`], as
//! `travatar_core::metrics::to_grey` uses. A grey value is compared in all
//! three channels, so a target stored as grey replicated to RGB and one
//! stored in colour give the same loss.

use burn::prelude::*;
use travatar_core::metrics::LUMA_WEIGHTS;

/// Grey of the last axis (`[..., 3]` linear RGB) replicated to 3 channels:
/// `[..., 3] -> [..., 3]`, every channel `0.2126 R + 0.7152 G + 0.0722 B`.
pub fn to_grey<const D: usize>(rgb: Tensor<D>) -> Tensor<D> {
    let dims = rgb.dims();
    assert_eq!(dims[D - 1], 3, "to_grey: the last axis must be RGB (3)");
    let w = Tensor::<1>::from_floats(LUMA_WEIGHTS, &rgb.device());
    let mut wshape = [1usize; D];
    wshape[D - 1] = 3;
    let g = (rgb * w.reshape(wshape)).sum_dim(D - 1);
    g.expand(dims)
}

/// Images `[B, 3, H, W]` with the items flagged in `mono` (`[B]`, 1 = grey
/// camera, 0 = colour; values in between blend) converted to grey in all
/// three channels, for the patch losses (VGG, GAN) on monochrome cameras.
pub fn grey_images(images: Tensor<4>, mono: Tensor<1>) -> Tensor<4> {
    let [b, c, h, w] = images.dims();
    assert_eq!(c, 3, "grey_images: images must be [B, 3, H, W]");
    assert_eq!(mono.dims(), [b], "grey_images: one mono flag per image");
    let lw = Tensor::<1>::from_floats(LUMA_WEIGHTS, &images.device()).reshape([1, 3, 1, 1]);
    let g = (images.clone() * lw).sum_dim(1).expand([b, 3, h, w]);
    let m = mono.reshape([b, 1, 1, 1]);
    images.clone() + (g - images) * m
}

/// The per-ray mono flag `[N]` (1.0 grey, 0.0 colour) of rays sampled from
/// cameras `camera [N]` (rig indices), given the rig's per-camera flags.
pub fn mono_per_ray(camera: Tensor<1, Int>, mono_cameras: &[bool]) -> Tensor<1> {
    let flags: Vec<f32> = mono_cameras
        .iter()
        .map(|&m| if m { 1.0 } else { 0.0 })
        .collect();
    let n = flags.len();
    Tensor::<1>::from_data(TensorData::new(flags, [n]), &camera.device()).select(0, camera)
}

/// The paper clips rendered values before the losses "to simulate the
/// truncation of the imaging process": `clamp(x, 0, max)` (gradients are
/// zero where the value was clipped).
pub fn clip_rendered<const D: usize>(rendered: Tensor<D>, max: f32) -> Tensor<D> {
    rendered.clamp(0.0, max)
}

/// L1 (mean absolute error) between predicted and target ray colours
/// `[N, 3]` (linear), a scalar `[1]`:
///
/// `sum_r w_r sum_c |p'_rc - t'_rc| / (3 sum_r w_r)`
///
/// where `p', t'` are the colours, or their grey (in all channels) for rays
/// with `mono_r = 1` (`mono [N]`, from [`mono_per_ray`]; fractional values
/// blend), and `w [N]` optional non-negative per-ray weights or a 0/1 mask
/// (`None`: all 1, the plain mean). All-zero weights give 0.
pub fn l1_loss(
    pred: Tensor<2>,
    target: Tensor<2>,
    mono: Option<Tensor<1>>,
    weight: Option<Tensor<1>>,
) -> Tensor<1> {
    let [n, c] = pred.dims();
    assert_eq!(c, 3, "l1_loss: colours must be [N, 3], got [{n}, {c}]");
    assert_eq!(
        target.dims(),
        [n, 3],
        "l1_loss: target must match the prediction"
    );
    let (pred, target) = match mono {
        Some(m) => {
            assert_eq!(m.dims(), [n], "l1_loss: one mono flag per ray");
            let m = m.reshape([n, 1]);
            let blend = |x: Tensor<2>| x.clone() + (to_grey(x.clone()) - x) * m.clone();
            (blend(pred), blend(target))
        }
        None => (pred, target),
    };
    let err = (pred - target).abs();
    match weight {
        None => err.mean(),
        Some(w) => {
            assert_eq!(w.dims(), [n], "l1_loss: one weight per ray");
            let num = (err.sum_dim(1) * w.clone().reshape([n, 1])).sum();
            num / w.sum().mul_scalar(3.0).clamp_min(1e-12)
        }
    }
}
