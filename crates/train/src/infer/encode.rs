//! The motion encoder's expression code of a dataset frame.

use anyhow::Result;
use burn::prelude::*;
use travatar_core::dataset::Dataset;

use crate::model::AvatarModel;
use crate::run::RunInfo;

/// The mean `z` of the encoder for frame `index` of `ds`.
pub fn encode_frame(
    model: &AvatarModel,
    info: &RunInfo,
    ds: &Dataset,
    index: u64,
    test: bool,
) -> Result<Vec<f32>> {
    let res = info.config.encoder_res;
    let views = info.encoder_input().views(ds, index, test)?;
    let device = model.template.device();
    let t = Tensor::<4>::from_data(TensorData::new(views, [1, 3, res, res]), &device);
    let code = model.encoder.forward(t);
    code.mu
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| anyhow::anyhow!("reading the expression code: {e:?}"))
}
