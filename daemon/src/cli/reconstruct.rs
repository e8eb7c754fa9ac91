//! `rigd reconstruct`. (being built)

/// Arguments of `rigd reconstruct`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `rigd reconstruct`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("rigd reconstruct is not built yet")
}
