//! `scenario router`: a plain zenoh router, for the router topology (the
//! compose file runs it, or `eclipse/zenoh` in its place, as
//! `AUCMDP_ROUTER` says). Multicast scouting is
//! off; it serves the endpoints it listens on until SIGINT or SIGTERM.

use net::{Mode, ZenohArgs};

/// Runs a router until the process is asked to stop.
pub async fn run(args: &ZenohArgs) -> anyhow::Result<()> {
    // The handlers first: a stop asked for while the router is still
    // opening is a clean stop (exit 0), not a death by the signal.
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    let session = tokio::select! {
        s = net::open(args, Mode::Router) => s?,
        _ = term.recv() => return Ok(()),
        _ = int.recv() => return Ok(()),
    };
    tracing::info!("router {} listening on {:?}", session.zid(), args.listen);
    tokio::select! {
        _ = term.recv() => {}
        _ = int.recv() => {}
    }
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing the router: {e}"))
}
