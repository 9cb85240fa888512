//! The registration queryable, `aucmdp/<run>/register/<patient>`: each
//! agent asks on its own patient's key, and the [`Registry`] answers; an
//! admission carries the patient's [`History`](protocol::wire::History)
//! from the [`Ledger`], so that an agent that (re)joins mid-run brings its
//! state up to the log's. A refusal is logged (a few in full, then one in a
//! thousand). After the finish, an agent says its farewell on the same key
//! ([`Farewell`](protocol::wire::Farewell)), and the answer echoes it.

use super::error::{lock, AuctioneerError};
use super::inbound::Inbound;
use super::open_step::Ledger;
use crate::registry::Registry;
use net::{decode_payload, Drops};
use protocol::keys::{Family, Keys};
use protocol::wire::{Message, Registration};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use tokio::sync::mpsc;
use zenoh::query::Queryable;
use zenoh::{Session, Wait};

/// Declares the registration queryable.
pub(super) async fn declare(
    session: &Session,
    keys: &Keys,
    registry: &Arc<Mutex<Registry>>,
    ledger: &Arc<Mutex<Ledger>>,
    drops: &Arc<Drops>,
    tx: &mpsc::UnboundedSender<Inbound>,
) -> Result<Queryable<()>, AuctioneerError> {
    let t = tx.clone();
    let (r, d, k, l) = (
        registry.clone(),
        drops.clone(),
        keys.clone(),
        ledger.clone(),
    );
    let refusals = AtomicU64::new(0);
    session
        .declare_queryable(keys.registrations())
        .callback(move |query| {
            let key = query.key_expr().as_str();
            let Some(key_patient) = k.patient_of(Family::Register, key) else {
                d.reject(key, "not a patient's registration key");
                return;
            };
            let request = match query.payload().map(decode_payload) {
                None => {
                    d.reject(key, "a registration query without a payload");
                    return;
                }
                Some(Err(e)) => {
                    d.reject(key, e);
                    return;
                }
                Some(Ok(Message::Register(request))) => request,
                Some(Ok(Message::Farewell(f))) if f.patient == key_patient => {
                    let _ = t.send(Inbound::Farewell(key_patient));
                    match net::encode(&Message::Farewell(f)) {
                        Ok(bytes) => {
                            if let Err(e) = query.reply(query.key_expr().clone(), bytes).wait() {
                                tracing::warn!("answering a farewell on {key}: {e}");
                            }
                        }
                        Err(e) => tracing::warn!("{e:#}"),
                    }
                    return;
                }
                Some(Ok(Message::Farewell(f))) => {
                    d.reject(
                        key,
                        format!(
                            "a farewell of patient {} on patient {key_patient}'s key",
                            f.patient
                        ),
                    );
                    return;
                }
                Some(Ok(other)) => {
                    d.reject(key, format!("an unexpected {} message", other.name()));
                    return;
                }
            };
            let admitted = lock(&r).register(key_patient, &request);
            let answer = match admitted {
                Ok(patient) => Registration::Accepted {
                    patient,
                    history: lock(&l).history(patient),
                },
                Err(refusal) => Registration::Refused {
                    reason: refusal.reason,
                    retry: refusal.retry,
                },
            };
            match &answer {
                Registration::Accepted { patient, history } => {
                    let _ = t.send(Inbound::Registered(*patient));
                    tracing::info!(
                        "registered patient {patient} ({} steps logged)",
                        history.logged
                    )
                }
                Registration::Refused { reason, .. } => {
                    // A flood of bad registrations cannot flood the log.
                    let n = refusals.fetch_add(1, Ordering::Relaxed) + 1;
                    if n <= 5 || n.is_multiple_of(1000) {
                        tracing::warn!("refused registration {n} on {key}: {reason}");
                    }
                }
            }
            match net::encode(&Message::Registration(answer)) {
                Ok(bytes) => {
                    if let Err(e) = query.reply(query.key_expr().clone(), bytes).wait() {
                        tracing::warn!("replying to a registration: {e}");
                    }
                }
                Err(e) => tracing::warn!("{e:#}"),
            }
        })
        .await
        .map_err(|e| {
            AuctioneerError::Zenoh(anyhow::anyhow!("declaring {}: {e}", keys.registrations()))
        })
}
