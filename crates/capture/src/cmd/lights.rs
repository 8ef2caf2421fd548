//! `travatar-capture lights` (placeholder until implemented).

/// Arguments of `travatar-capture lights`.
#[derive(clap::Args)]
pub struct LightsArgs {}

/// Runs `travatar-capture lights`.
pub fn run(_args: LightsArgs) -> anyhow::Result<()> {
    anyhow::bail!("lights is being implemented")
}
