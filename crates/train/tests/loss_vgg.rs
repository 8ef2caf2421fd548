//! The VGG-16 perceptual loss on generated weights: the tensor file round
//! trip and its checks, shape errors naming the tensor, 0 for identical
//! patches, positive otherwise, gradients to the prediction only.

use std::collections::BTreeMap;
use std::path::PathBuf;

use burn::prelude::*;
use burn::tensor::Distribution;
use travatar_train::io::{TensorEntry, read_tensor_file, write_tensor_file};
use travatar_train::loss::vgg::vgg16_tensor_shapes;
use travatar_train::loss::*;

fn device() -> Device {
    Device::flex().autodiff()
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("travatar-loss-vgg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Weights of VGG-16's shapes: a small deterministic pseudo-random He-like
/// scale, so activations neither vanish nor blow up.
fn generated_weights() -> BTreeMap<String, TensorEntry> {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    vgg16_tensor_shapes()
        .into_iter()
        .map(|(name, shape)| {
            let n: usize = shape.iter().product();
            let scale = if shape.len() == 4 {
                (6.0 / (shape[1] * 9) as f32).sqrt()
            } else {
                0.01
            };
            let data = (0..n).map(|_| next() * scale).collect();
            (name, TensorEntry { shape, data })
        })
        .collect()
}

#[test]
fn tensor_file_round_trip_and_checks() {
    let p = temp("small.safetensors");
    let mut t = BTreeMap::new();
    t.insert(
        "a".to_string(),
        TensorEntry {
            shape: vec![2, 3],
            data: vec![1.0, 2.0, 3.0, 4.0, 5.0, -6.5],
        },
    );
    t.insert(
        "b.bias".to_string(),
        TensorEntry {
            shape: vec![1],
            data: vec![0.25],
        },
    );
    let mut meta = BTreeMap::new();
    meta.insert("source".to_string(), "test".to_string());
    write_tensor_file(&p, &t, &meta).unwrap();
    assert_eq!(read_tensor_file(&p).unwrap(), t);
    // The header length is a multiple of 8 (safetensors' alignment).
    let bytes = std::fs::read(&p).unwrap();
    assert_eq!(u64::from_le_bytes(bytes[..8].try_into().unwrap()) % 8, 0);
    // Truncated data is refused, naming the tensor.
    std::fs::write(&p, &bytes[..bytes.len() - 4]).unwrap();
    let e = read_tensor_file(&p).unwrap_err().to_string();
    assert!(
        e.contains("small.safetensors") && e.contains("b.bias"),
        "{e}"
    );
    std::fs::write(&p, b"abc").unwrap();
    assert!(read_tensor_file(&p).is_err());
    // Shape and data disagree: refused when writing.
    t.get_mut("a").unwrap().shape = vec![4];
    assert!(write_tensor_file(&p, &t, &BTreeMap::new()).is_err());
}

#[test]
fn weights_load_and_wrong_shapes_are_refused() {
    let d = device();
    let mut w = generated_weights();
    let p = temp("vgg16.safetensors");
    // An extra (classifier) tensor is ignored.
    w.insert(
        "classifier.0.bias".into(),
        TensorEntry {
            shape: vec![2],
            data: vec![0.0, 0.0],
        },
    );
    write_tensor_file(&p, &w, &BTreeMap::new()).unwrap();
    let net = Vgg16::load(&p, &d).unwrap();
    assert_eq!(net.convs.len(), 10);
    assert_eq!(net.convs[9].weight.dims(), [512, 512, 3, 3]);
    let w0 = values(net.convs[0].weight.val());
    assert_eq!(w0, w["features.0.weight"].data);

    let mut bad = w.clone();
    bad.get_mut("features.5.weight").unwrap().shape = vec![128, 64, 9];
    write_tensor_file(&p, &bad, &BTreeMap::new()).unwrap();
    let e = Vgg16::load(&p, &d).unwrap_err().to_string();
    assert!(
        e.contains("features.5.weight") && e.contains("[128, 64, 3, 3]") && e.contains("vgg16"),
        "{e}"
    );
    let mut missing = w;
    missing.remove("features.21.bias");
    write_tensor_file(&p, &missing, &BTreeMap::new()).unwrap();
    let e = Vgg16::load(&p, &d).unwrap_err().to_string();
    assert!(
        e.contains("features.21.bias") && e.contains("missing"),
        "{e}"
    );
}

#[test]
fn no_file_skips_with_a_warning() {
    let d = device();
    assert!(
        VggLoss::from_config(&VggLossConfig::new(), &d)
            .unwrap()
            .is_none()
    );
    let cfg = VggLossConfig::new().with_weights(Some("/nonexistent/vgg.safetensors".into()));
    assert!(VggLoss::from_config(&cfg, &d).is_err());
}

#[test]
fn loss_is_zero_for_identical_positive_otherwise_and_differentiable() {
    let d = device();
    let p = temp("vgg16b.safetensors");
    write_tensor_file(&p, &generated_weights(), &BTreeMap::new()).unwrap();
    let cfg = VggLossConfig::new().with_weights(Some(p.to_string_lossy().into_owned()));
    let loss = VggLoss::from_config(&cfg, &d).unwrap().unwrap();
    let target = Tensor::<4>::random([1, 3, 8, 8], Distribution::Uniform(0.0, 1.0), &d);
    let feats = loss.net.features(target.clone());
    let dims: Vec<_> = feats.iter().map(|f| f.dims()).collect();
    assert_eq!(
        dims,
        [
            [1, 64, 8, 8],
            [1, 128, 4, 4],
            [1, 256, 2, 2],
            [1, 512, 1, 1]
        ]
    );
    assert_eq!(scalar(loss.forward(target.clone(), target.clone())), 0.0);
    let pred = (target.clone() + Tensor::random([1, 3, 8, 8], Distribution::Normal(0.0, 0.1), &d))
        .require_grad();
    let l = loss.forward(pred.clone(), target.clone());
    let v = scalar(l.clone());
    assert!(v > 0.0 && v.is_finite(), "{v}");
    let g = l.backward();
    let gp = values(pred.grad(&g).expect("gradient to the prediction"));
    assert!(gp.iter().all(|x| x.is_finite()) && gp.iter().any(|x| *x != 0.0));
    // The network is frozen.
    assert!(loss.net.convs[0].weight.grad(&g).is_none());
    // Random (untrained) weights also run.
    let r = VggLoss::new(Vgg16::random(&d), &VggLossConfig::new());
    assert!(scalar(r.forward(pred, target)) > 0.0);
}

#[test]
fn srgb_encoding_matches_the_core_and_is_differentiable() {
    use travatar_core::scene::linear_to_srgb;
    use travatar_train::loss::vgg::srgb_encode;
    let d = device();
    let xs = [0.0f32, 0.001, 0.0031308, 0.01, 0.18, 0.5, 1.0, 1.5];
    let got = values(srgb_encode(Tensor::<1>::from_floats(xs, &d)));
    for (x, g) in xs.iter().zip(&got) {
        let want = linear_to_srgb(x.clamp(0.0, 1.0));
        assert!((g - want).abs() < 1e-5, "srgb({x}) = {g}, core says {want}");
    }
    let t = Tensor::<1, burn::tensor::Float>::from_floats([0.0f32, 0.002, 0.2], &d).require_grad();
    let g = srgb_encode(t.clone()).sum().backward();
    let grad = values(t.grad(&g).unwrap());
    assert!(grad.iter().all(|v| v.is_finite() && *v > 0.0), "{grad:?}");
}
