//! The run's status: the document the main task keeps up to date, and the
//! queryable `aucmdp/<run>/status` that answers it as JSON. The queryable
//! never takes the open step's lock (a put under that lock can wait on a
//! congested link): it reads the live round from an atomic.

use super::error::{lock, AuctioneerError};
use super::state::RunState;
use net::Drops;
use protocol::keys::Keys;
use protocol::wire::Status;
use protocol::PatientId;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use zenoh::bytes::Encoding;
use zenoh::query::Queryable;
use zenoh::{Session, Wait};

/// Declares the status queryable.
pub(super) async fn declare(
    session: &Session,
    keys: &Keys,
    status: &Arc<Mutex<Status>>,
    drops: &Arc<Drops>,
    round: &Arc<AtomicU32>,
) -> Result<Queryable<()>, AuctioneerError> {
    let (s, d, r) = (status.clone(), drops.clone(), round.clone());
    session
        .declare_queryable(keys.status())
        .callback(move |query| {
            let doc = {
                let mut doc = lock(&s).clone();
                doc.dropped = d.dropped();
                doc.ignored = d.ignored();
                if doc.phase == "running" {
                    doc.round = r.load(Ordering::Relaxed);
                }
                doc
            };
            let body = serde_json::to_vec(&doc).unwrap_or_default();
            if let Err(e) = query
                .reply(query.key_expr().clone(), body)
                .encoding(Encoding::APPLICATION_JSON)
                .wait()
            {
                tracing::warn!("replying to a status query: {e}");
            }
        })
        .await
        .map_err(|e| AuctioneerError::Zenoh(anyhow::anyhow!("declaring {}: {e}", keys.status())))
}

impl RunState<'_> {
    pub(super) fn publish_status(&self) {
        let mut s = lock(&self.status);
        s.step = self.step;
        s.round = self.round.load(Ordering::Relaxed);
        s.active = self.roster.active().into_iter().collect();
        s.departed = (0..self.n)
            .filter(|&p| self.roster.departed[p].is_some())
            .map(|p| p as PatientId)
            .collect();
    }
}
