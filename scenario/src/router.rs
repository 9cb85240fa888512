//! `scenario router`: a plain zenoh router, for the router topology (the
//! compose file runs `eclipse/zenoh` in its place). Multicast scouting is
//! off; it serves the endpoints it listens on until SIGINT or SIGTERM.

use net::{Mode, ZenohArgs};

/// Runs a router until the process is asked to stop.
pub async fn run(args: &ZenohArgs) -> anyhow::Result<()> {
    let session = net::open(args, Mode::Router).await?;
    tracing::info!("router {} listening on {:?}", session.zid(), args.listen);
    wait_for_stop().await?;
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing the router: {e}"))
}

async fn wait_for_stop() -> anyhow::Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = signal(SignalKind::terminate())?;
    tokio::select! {
        r = tokio::signal::ctrl_c() => r?,
        _ = term.recv() => {}
    }
    Ok(())
}
