//! Light positivity (not in the paper): no light may make a voxel emit
//! negative radiance.
//!
//! The appearance decoder is linear in the light vector, so its response to
//! any light is the sum of its responses to the single lights. Nothing in
//! the photometric loss keeps those single-light responses non-negative:
//! a capture lit by group patterns over a uniform base light (the synthetic
//! stage plays 7 lights at full power over all 356 at 0.05) sees every
//! light in every frame, so large positive and negative responses that
//! cancel on the capture's patterns fit it as well as physical ones.
//! Measured on the first demo avatar (`decoders.onnx`, z = 0, frontal
//! view, voxels of density > 0.5): a single light from below-behind gave a
//! mean radiance of -0.016 in red, and the uniform light a blue-tinted mean
//! (R 0.0120, G 0.0128, B 0.0136) where the subject's skin is red above
//! blue. Under an environment map, which weights the lights unlike any
//! pattern, those cancellations no longer hold: the relit avatar came out
//! pale and blue-grey, with teal hair.
//!
//! `L_pos = scale * mean(relu(-f(z, e_i, d)))` over every voxel colour of
//! the appearance slab, for a few lights `i` drawn per step (`e_i` is light
//! `i` alone at full power 1.0). Since `f` is linear in `l`, driving every
//! single-light response to `>= 0` makes the response to every
//! non-negative light vector `>= 0`. `z` is detached: the term shapes the
//! decoder, not the codes the encoder gives.

use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::model::appearance::AppearanceDecoder;

/// `L_pos` for the codes `z [B, z_dim]` and view directions `view [B, 3]`
/// (as the decoder takes them) of the step, each decoded under every light index of `lights` alone,
/// times `scale` (L1's radiance units).
///
/// # Panics
/// If `lights` is empty or names a light past the decoder's count.
pub fn light_positivity(
    decoder: &AppearanceDecoder,
    z: Tensor<2>,
    view: Tensor<2>,
    lights: &[usize],
    scale: f32,
) -> Tensor<1> {
    let [b, _] = z.dims();
    let (k, n) = (lights.len(), decoder.n_lights);
    assert!(k > 0, "light_positivity needs at least one light");
    let mut one_hot = vec![0.0f32; k * b * n];
    for (j, &i) in lights.iter().enumerate() {
        assert!(i < n, "light {i} of {n}");
        for item in 0..b {
            one_hot[(j * b + item) * n + i] = 1.0;
        }
    }
    let device = z.device();
    let light = Tensor::<2>::from_data(TensorData::new(one_hot, [k * b, n]), &device);
    let rep = |t: Tensor<2>| Tensor::cat(vec![t; k], 0);
    let out = decoder.forward_slab(rep(z.detach()), light, rep(view));
    relu(out.neg()).mean().mul_scalar(scale)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::appearance::AppearanceDecoderConfig;

    #[test]
    fn zero_for_a_non_negative_decoder_and_positive_after_a_sign_flip() {
        let d = Device::flex();
        let dec = AppearanceDecoderConfig::new(8, 16, 4, 4, 8, 4).init(&d);
        let z = Tensor::<2>::zeros([2, 8], &d);
        let view = Tensor::<2>::from_data(
            TensorData::new(vec![0.0, 0.0, 1.0, 0.0, 1.0, 0.0], [2, 3]),
            &d,
        );
        // A fresh decoder's slab is `s (0.25 F_lin + A mean(l))`: whether it
        // is negative anywhere depends on the random weights, so measure
        // the penalty against its definition on the same inputs.
        let lights = [3usize, 11];
        let got =
            light_positivity(&dec, z.clone(), view.clone(), &lights, 2.0).into_scalar::<f32>();
        let mut want = 0.0f64;
        let mut count = 0usize;
        for &i in &lights {
            let mut l = vec![0.0f32; 2 * 16];
            l[i] = 1.0;
            l[16 + i] = 1.0;
            let l = Tensor::<2>::from_data(TensorData::new(l, [2, 16]), &d);
            let v = dec
                .forward_slab(z.clone(), l, view.clone())
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            want += v.iter().map(|x| (-x).max(0.0) as f64).sum::<f64>();
            count += v.len();
        }
        let want = 2.0 * want / count as f64;
        assert!(
            (got as f64 - want).abs() <= 1e-6 * want.max(1e-3),
            "{got} vs {want}"
        );
        // With the light branch zeroed the slab is `s A mean(l)`: no penalty
        // for the starting `A = 1`, and exactly `scale mean(l)` = 2 / 16 for
        // `A = -1`.
        let mut flat = dec;
        if let Some(fc) = flat.light_fc.as_mut() {
            fc.weight = burn::module::Param::from_tensor(fc.weight.val().zeros_like());
        }
        let at = |dec: &AppearanceDecoder| {
            light_positivity(dec, z.clone(), view.clone(), &lights, 2.0).into_scalar::<f32>()
        };
        assert_eq!(at(&flat), 0.0);
        flat.base = burn::module::Param::from_tensor(flat.base.val().neg());
        assert!((at(&flat) - 2.0 / 16.0).abs() < 1e-6, "{}", at(&flat));
    }
}
