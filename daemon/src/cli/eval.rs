//! `rigd eval`. (being built)

/// Arguments of `rigd eval`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `rigd eval`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("rigd eval is not built yet")
}
