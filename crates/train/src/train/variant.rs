//! The paper's model and its ablation baselines: `--variant` and run.json's
//! `variant`.

use travatar_core::config::AppearanceVariant;

/// The paper's model and its ablation baselines (section 5.4). The names on
/// the command line and in run.json are `ours`, `nl`, `nl-env`, `nl-lcl` and
/// `nl-ts`; the variants' docs are also `--variant`'s help (`nl-ts`: see
/// [`super::FitOptions::teacher`] and [`super::teacher`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Variant {
    /// The linear light branch.
    Ours,
    /// NL: light concatenated to the input of a non-linear decoder.
    Nl,
    /// NL + ENV: NL trained on environment-map lighting (a property of the
    /// dataset: train it on a capture lit by simulated environments).
    NlEnv,
    /// NL + LCL: NL with a lighting consistency loss.
    NlLcl,
    /// NL + TS: NL trained in two stages: the second on what a first-stage
    /// OLAT model (a finished `ours` run, `--teacher`) renders under
    /// environments.
    NlTs,
}

impl Variant {
    /// The name on the command line and in run.json.
    pub fn name(self) -> String {
        use clap::ValueEnum;
        self.to_possible_value()
            .expect("every variant has a name")
            .get_name()
            .to_string()
    }

    /// The appearance decoder of the variant.
    pub fn appearance(self) -> AppearanceVariant {
        match self {
            Variant::Ours => AppearanceVariant::Ours,
            _ => AppearanceVariant::Nl,
        }
    }
}
