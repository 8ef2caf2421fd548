//! The lighting-consistency loss of the paper's `NL + LCL` ablation (after
//! Yeh et al. 2022): a decoder that is not linear in the light by
//! construction is asked to be, on the step's own light vectors. Each light
//! `l` is split by a random 0/1 mask `m` into `l m` and `l (1 - m)`, and
//!
//! `L_LCL = mean |f(z, l m, d) + f(z, l (1 - m), d) - f(z, l, d)|`
//!
//! over every voxel colour of the appearance slab (all three passes in one
//! batch of `3 B`), times `scale` (the photometric image scale, so the
//! term is in the same units as L1).

use burn::prelude::*;

use crate::model::appearance::AppearanceDecoder;

/// `L_LCL` for `z [B, z_dim]`, `light [B, n]`, `view [B, 3]` and the masks
/// `mask [B, n]` (0 or 1).
pub fn lighting_consistency(
    decoder: &AppearanceDecoder,
    z: Tensor<2>,
    light: Tensor<2>,
    view: Tensor<2>,
    mask: Tensor<2>,
    scale: f32,
) -> Tensor<1> {
    let [b, _] = z.dims();
    let a = light.clone() * mask.clone();
    let c = light.clone() * mask.neg().add_scalar(1.0);
    let rep = |t: Tensor<2>| Tensor::cat(vec![t.clone(), t.clone(), t], 0);
    let out = decoder.forward_slab(rep(z), Tensor::cat(vec![a, c, light], 0), rep(view));
    let fa = out.clone().narrow(0, 0, b);
    let fc = out.clone().narrow(0, b, b);
    let fl = out.narrow(0, 2 * b, b);
    (fa + fc - fl).abs().mean().mul_scalar(scale)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::appearance::AppearanceDecoderConfig;
    use travatar_core::config::AppearanceVariant;

    fn inputs(d: &Device) -> [Tensor<2>; 4] {
        let r = |shape: [usize; 2], seed: u64| {
            let n = shape[0] * shape[1];
            let v: Vec<f32> = (0..n)
                .map(|i| (((i as u64 + 1) * (seed * 2654435761 + 1)) % 1000) as f32 / 1000.0)
                .collect();
            Tensor::<2>::from_data(TensorData::new(v, shape), d)
        };
        let mask = r([2, 16], 3).greater_elem(0.5).float();
        [r([2, 16], 1), r([2, 16], 2), r([2, 3], 4), mask]
    }

    #[test]
    fn zero_for_the_linear_decoder_and_not_for_nl() {
        let d = Device::flex();
        let [z, l, v, m] = inputs(&d);
        for (variant, zero) in [
            (AppearanceVariant::Ours, true),
            (AppearanceVariant::Nl, false),
        ] {
            let dec = AppearanceDecoderConfig::new(16, 16, 4, 4, 8, 4)
                .with_variant(variant)
                .init(&d);
            let mean_out = dec
                .forward_slab(z.clone(), l.clone(), v.clone())
                .abs()
                .mean()
                .into_scalar::<f32>();
            let lcl = lighting_consistency(&dec, z.clone(), l.clone(), v.clone(), m.clone(), 1.0)
                .into_scalar::<f32>();
            if zero {
                assert!(lcl < 1e-5 * mean_out, "{lcl} vs {mean_out}");
            } else {
                assert!(lcl > 1e-3 * mean_out, "{lcl} vs {mean_out}");
            }
        }
    }
}
