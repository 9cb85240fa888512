//! `scenario router`: a plain zenoh router.

use super::input;
use anyhow::{bail, Context, Result};

/// The command's flags.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub zenoh: net::ZenohArgs,
}

pub fn run(args: Args) -> Result<()> {
    let zenoh = &args.zenoh;
    if zenoh.listen.is_empty() && zenoh.zenoh_config.is_none() {
        bail!(input(
            "give --zenoh-config DIR/router.json5 (a deployment's router: its users and access control) or --listen ENDPOINT"
        ));
    }
    zenoh
        .config(net::Mode::Router)
        .map_err(|e| input(e.to_string()))?;
    let runtime = net::runtime(2).context("starting the runtime")?;
    runtime.block_on(scenario::live::router::run(zenoh))
}
