//! `rigd serve`. (being built)

/// Arguments of `rigd serve`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `rigd serve`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("rigd serve is not built yet")
}
