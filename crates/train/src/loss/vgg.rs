//! The VGG-16 perceptual loss `L_VGG` on image patches `[B, 3, H, W]`.
//!
//! The feature extractor is torchvision's `vgg16().features` up to `relu4_3`
//! (13 conv 3x3 + ReLU layers, max-pooling 2x2 between the blocks), with
//! ImageNet's input normalisation `(x - mean) / std`, `mean = (0.485, 0.456,
//! 0.406)`, `std = (0.229, 0.224, 0.225)`. ImageNet's images, whose
//! statistics those are and on which the network learned, are sRGB-encoded,
//! so the loss first encodes the linear patches with sRGB's transfer
//! function ([`srgb_encode`]): the network sees display-referred values, as
//! it did in training, and dark regions (hair, eyes) weigh as they look
//! rather than as their linear radiance. The loss compares the activations
//! after `relu1_2, relu2_2, relu3_3, relu4_3`:
//!
//! `L_VGG = sum_l w_l mean |phi_l(pred) - phi_l(target)|`
//!
//! (the mean over the batch, channels and pixels of layer `l`; the target's
//! features are detached). The network's weights are frozen: gradients flow
//! to the images only.
//!
//! The weights cannot be downloaded here; they load from a user-given
//! [tensor file](crate::io) holding torchvision's names
//! `features.{i}.weight` `[c_out, c_in, 3, 3]` and `features.{i}.bias`
//! `[c_out]` for the conv indices `i` of [`VGG16_CONVS`] (other tensors, such
//! as the classifier's, are ignored). `scripts/convert_vgg16.py` writes it
//! from torchvision's pretrained VGG-16. Without a file the loss is skipped
//! with a warning ([`VggLoss::from_config`]).

use std::collections::BTreeMap;
use std::path::Path;

use burn::module::Param;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use travatar_core::{Error, Result};

use crate::io::{TensorEntry, read_tensor_file};

/// sRGB's transfer function (IEC 61966-2-1) on linear values clamped to
/// `[0, 1]`: `12.92 x` up to 0.0031308, `1.055 x^(1/2.4) - 0.055` above;
/// differentiable (the power's argument is kept off 0).
pub fn srgb_encode<const D: usize>(linear: Tensor<D>) -> Tensor<D> {
    let x = linear.clamp(0.0, 1.0);
    let low = x.clone().mul_scalar(12.92);
    let high = x
        .clone()
        .clamp_min(0.0031308)
        .powf_scalar(1.0 / 2.4)
        .mul_scalar(1.055)
        .add_scalar(-0.055);
    low.mask_where(x.greater_elem(0.0031308), high)
}

/// The convolutions of VGG-16 up to `relu4_3`: `(torchvision index in
/// features, c_in, c_out)`.
pub const VGG16_CONVS: [(usize, usize, usize); 10] = [
    (0, 3, 64),
    (2, 64, 64),
    (5, 64, 128),
    (7, 128, 128),
    (10, 128, 256),
    (12, 256, 256),
    (14, 256, 256),
    (17, 256, 512),
    (19, 512, 512),
    (21, 512, 512),
];

/// How many convolutions each block has; a block ends at `relu1_2`,
/// `relu2_2`, `relu3_3`, `relu4_3`.
pub const VGG16_BLOCKS: [usize; 4] = [2, 2, 3, 3];

/// Names of the layers whose activations the loss compares.
pub const VGG16_LAYERS: [&str; 4] = ["relu1_2", "relu2_2", "relu3_3", "relu4_3"];

/// ImageNet mean of the RGB channels.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet standard deviation of the RGB channels.
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Every tensor the weight file must hold, with its shape, in network order.
pub fn vgg16_tensor_shapes() -> Vec<(String, Vec<usize>)> {
    VGG16_CONVS
        .iter()
        .flat_map(|&(i, cin, cout)| {
            [
                (format!("features.{i}.weight"), vec![cout, cin, 3, 3]),
                (format!("features.{i}.bias"), vec![cout]),
            ]
        })
        .collect()
}

/// VGG-16's feature extractor up to `relu4_3` (frozen).
#[derive(Module, Debug)]
pub struct Vgg16 {
    /// The 10 convolutions (3x3, padding 1).
    pub convs: Vec<Conv2d>,
    /// 2x2 max-pooling between blocks.
    pub pool: MaxPool2d,
}

fn conv(cin: usize, cout: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([cin, cout], [3, 3])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(device)
}

fn pool() -> MaxPool2d {
    MaxPool2dConfig::new([2, 2]).with_strides([2, 2]).init()
}

impl Vgg16 {
    /// A network with randomly initialised weights (Kaiming; for tests and
    /// timing only: its features mean nothing).
    pub fn random(device: &Device) -> Self {
        Vgg16 {
            convs: VGG16_CONVS
                .iter()
                .map(|&(_, cin, cout)| conv(cin, cout, device))
                .collect(),
            pool: pool(),
        }
        .no_grad()
    }

    /// Loads the weights from a tensor file (see the module docs). Errors
    /// name the file and the missing or mis-shaped tensor.
    pub fn load(path: &Path, device: &Device) -> Result<Self> {
        let tensors = read_tensor_file(path)?;
        Self::from_tensors(&tensors, device).map_err(|m| Error::format(path, m))
    }

    /// The network from named tensors (torchvision's names; see the module
    /// docs). The error names the tensor and the shape it must have.
    pub fn from_tensors(
        tensors: &BTreeMap<String, TensorEntry>,
        device: &Device,
    ) -> std::result::Result<Self, String> {
        let get = |name: &str, shape: &[usize]| -> std::result::Result<TensorEntry, String> {
            let t = tensors.get(name).ok_or_else(|| {
                format!("VGG-16 weights: tensor {name} (shape {shape:?}) is missing")
            })?;
            if t.shape != shape {
                return Err(format!(
                    "VGG-16 weights: tensor {name} has shape {:?}, expected {shape:?}",
                    t.shape
                ));
            }
            if let Some(k) = t.data.iter().position(|v| !v.is_finite()) {
                return Err(format!(
                    "VGG-16 weights: tensor {name}: value {k} is not finite"
                ));
            }
            Ok(t.clone())
        };
        let mut convs = Vec::with_capacity(VGG16_CONVS.len());
        for &(i, cin, cout) in &VGG16_CONVS {
            let w = get(&format!("features.{i}.weight"), &[cout, cin, 3, 3])?;
            let b = get(&format!("features.{i}.bias"), &[cout])?;
            let mut c = conv(cin, cout, device);
            c.weight = Param::from_tensor(Tensor::from_data(
                TensorData::new(w.data, [cout, cin, 3, 3]),
                device,
            ));
            c.bias = Some(Param::from_tensor(Tensor::from_data(
                TensorData::new(b.data, [cout]),
                device,
            )));
            convs.push(c);
        }
        Ok(Vgg16 {
            convs,
            pool: pool(),
        }
        .no_grad())
    }

    /// The activations after `relu1_2, relu2_2, relu3_3, relu4_3` of images
    /// `[B, 3, H, W]` (linear RGB in `[0, 1]`; ImageNet-normalised here).
    /// `H` and `W` should be at least 8.
    pub fn features(&self, images: Tensor<4>) -> Vec<Tensor<4>> {
        let [_, c, _, _] = images.dims();
        assert_eq!(c, 3, "VGG-16 takes RGB images [B, 3, H, W]");
        let device = images.device();
        let mean = Tensor::<1>::from_floats(IMAGENET_MEAN, &device).reshape([1, 3, 1, 1]);
        let std = Tensor::<1>::from_floats(IMAGENET_STD, &device).reshape([1, 3, 1, 1]);
        let mut x = (images - mean) / std;
        let mut out = Vec::with_capacity(VGG16_BLOCKS.len());
        let mut convs = self.convs.iter();
        for (b, &n) in VGG16_BLOCKS.iter().enumerate() {
            if b > 0 {
                x = self.pool.forward(x);
            }
            for _ in 0..n {
                x = relu(convs.next().expect("10 convolutions").forward(x));
            }
            out.push(x.clone());
        }
        out
    }
}

/// Configuration of [`VggLoss`].
#[derive(Config, Debug)]
pub struct VggLossConfig {
    /// The weight file (see the module docs); `None` skips the loss with a
    /// warning.
    #[config(default = "None")]
    pub weights: Option<String>,
    /// Weight of each compared layer (`relu1_2, relu2_2, relu3_3, relu4_3`).
    #[config(default = "[1.0, 1.0, 1.0, 1.0]")]
    pub layer_weights: [f64; 4],
}

/// The perceptual loss; see the module docs.
#[derive(Debug, Clone)]
pub struct VggLoss {
    /// The frozen feature extractor.
    pub net: Vgg16,
    /// Per-layer weights.
    pub layer_weights: [f64; 4],
}

impl VggLoss {
    /// The loss of `config`: `Ok(None)` after a warning on stderr when no
    /// weight file is given, an error when the file is unreadable or wrong.
    pub fn from_config(config: &VggLossConfig, device: &Device) -> Result<Option<Self>> {
        match &config.weights {
            None => {
                eprintln!(
                    "travatar-train: warning: no VGG-16 weight file given, the perceptual \
                     (VGG) loss is skipped; write one with scripts/convert_vgg16.py"
                );
                Ok(None)
            }
            Some(p) => Ok(Some(VggLoss {
                net: Vgg16::load(Path::new(p), device)?,
                layer_weights: config.layer_weights,
            })),
        }
    }

    /// A loss over the given network with `config`'s layer weights.
    pub fn new(net: Vgg16, config: &VggLossConfig) -> Self {
        VggLoss {
            net,
            layer_weights: config.layer_weights,
        }
    }

    /// `L_VGG(pred, target)` of linear patches `[B, 3, H, W]` (values in
    /// `[0, 1]`, sRGB-encoded before the network), a scalar `[1]`.
    pub fn forward(&self, pred: Tensor<4>, target: Tensor<4>) -> Tensor<1> {
        assert_eq!(
            pred.dims(),
            target.dims(),
            "VGG loss: prediction and target patches differ in shape"
        );
        let fp = self.net.features(srgb_encode(pred));
        let ft = self.net.features(srgb_encode(target.detach()));
        let mut total: Option<Tensor<1>> = None;
        for ((p, t), &w) in fp.into_iter().zip(ft).zip(&self.layer_weights) {
            if w == 0.0 {
                continue;
            }
            let d = (p - t.detach()).abs().mean().mul_scalar(w);
            total = Some(match total {
                Some(s) => s + d,
                None => d,
            });
        }
        total.unwrap_or_else(|| Tensor::zeros([1], &self.net.convs[0].weight.device()))
    }
}
