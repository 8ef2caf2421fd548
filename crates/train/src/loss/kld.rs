//! The KL divergence `L_KLD` (weight 0.001) of the expression code's
//! Gaussian to `N(0, 1)`, MVP's formula
//! `mean(-0.5 - logstd + 0.5 mu^2 + 0.5 exp(2 logstd))` over the batch and
//! the code (the encoder's [`crate::model::encoder::kl_divergence`]).

use burn::prelude::*;

use crate::model::encoder::kl_divergence;

/// `L_KLD` of `mu, logstd [B, z_dim]`, a scalar `[1]`.
pub fn kld_loss(mu: Tensor<2>, logstd: Tensor<2>) -> Tensor<1> {
    kl_divergence(mu, logstd)
}
