//! How a run draws its rays (`run.json`'s `sampling`).
//!
//! New runs draw most rays where the head is (the image against its plate,
//! dilated: `travatar_core::dataset::mask::plate_difference_mask`) with the
//! importance weights that keep L1 an unbiased estimate of the image's
//! ([`crate::render::rays`]), and count the GAN/VGG patch's rays in L1 too.
//! Runs written before this have no `sampling` in `run.json` and keep
//! uniform rays and L1 on them alone, so they resume exactly.

use serde::{Deserialize, Serialize};

/// The share of rays new runs draw on the head.
pub const DEFAULT_FOCUS_FRACTION: f32 = 0.8;

/// Ray sampling of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RaySampling {
    /// Share of each image's rays drawn inside its head mask (0: uniform).
    pub focus_fraction: f32,
    /// The patch's rays count in L1 (weight 1 each) beside the sampled ones.
    pub patches_in_l1: bool,
}

/// Which rays L1 compares (`fit --l1-rays`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum L1Rays {
    /// The sampled rays and the patch's.
    #[default]
    All,
    /// The sampled rays only (runs before this option).
    Sampled,
}

impl RaySampling {
    /// A new run's sampling: `focus_fraction` of the rays on the head, L1 on
    /// `l1_rays`.
    pub fn new(focus_fraction: f32, l1_rays: L1Rays) -> RaySampling {
        RaySampling {
            focus_fraction,
            patches_in_l1: l1_rays == L1Rays::All,
        }
    }
}
