//! `rigd serve`: parses the configuration and runs [`crate::serve::Server`] until SIGINT or
//! SIGTERM.

use crate::config::ServeArgs;
use crate::serve::{Server, signal};

/// Arguments of `rigd serve` (every flag also has an environment variable).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The configuration flags.
    #[command(flatten)]
    pub serve: ServeArgs,
}

/// Runs `rigd serve`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = args.serve.load()?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("rigd")
        .build()?;
    runtime.block_on(async move {
        let server = Server::bind(config).await?;
        server.run(signal()).await
    })
}
