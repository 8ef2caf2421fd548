//! `travatar-capture plan` (placeholder until implemented).

/// Arguments of `travatar-capture plan`.
#[derive(clap::Args)]
pub struct PlanArgs {}

/// Runs `travatar-capture plan`.
pub fn run(_args: PlanArgs) -> anyhow::Result<()> {
    anyhow::bail!("plan is being implemented")
}
