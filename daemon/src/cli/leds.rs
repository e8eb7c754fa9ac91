//! `rigd leds ...`: bench tools for an LED controller. (being built)

/// The `leds` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// List serial ports.
    List,
}

/// Runs a `leds` subcommand.
pub fn run(_command: Command) -> anyhow::Result<()> {
    anyhow::bail!("rigd leds is not built yet")
}
