//! The events the subscribers and the router watch pass to the main task,
//! and the subscription to a family of the patients' own keys.

use super::error::AuctioneerError;
use net::{decode_sample, Drops};
use protocol::keys::{Family, Keys};
use protocol::wire::{Demand, Message, Report};
use protocol::PatientId;
use std::sync::Arc;
use zenoh::pubsub::Subscriber;
use zenoh::Session;

/// What the subscribers pass to the main loop, in arrival order.
#[derive(Debug)]
pub(super) enum Inbound {
    /// The step's allocation is published; its outcome is in the open.
    StepDone,
    /// Publishing from the bid subscriber's callback failed.
    Failed(AuctioneerError),
    Report(PatientId, Report),
    /// An answer to a round of the prices, from the patient's own key.
    Demand(PatientId, Demand),
    Joined(PatientId),
    /// A registration was accepted.
    Registered(PatientId),
    Left(PatientId),
    /// After the finish: the patient's agent heard it and is leaving.
    Farewell(PatientId),
    CollectorJoined,
    /// This process lost its router (it is a client), or has it again.
    RouterLost,
    RouterBack,
}

/// Subscribes to `family`'s keys of every patient
/// (`Keys::family_wildcard`): a message on patient p's own key goes to `take(p, key,
/// message)`, which names the kind of one it does not take. A key of no
/// patient, a payload that does not decode and a message of another kind
/// are dropped and counted, naming the key.
pub(super) async fn subscribe_patients(
    session: &Session,
    keys: &Keys,
    family: Family,
    drops: &Arc<Drops>,
    take: impl Fn(PatientId, &str, Message) -> Result<(), &'static str> + Send + Sync + 'static,
) -> Result<Subscriber<()>, AuctioneerError> {
    let (d, k) = (drops.clone(), keys.clone());
    let wildcard = keys.family_wildcard(family);
    let subscriber = session
        .declare_subscriber(wildcard.clone())
        .callback(move |sample| {
            let key = sample.key_expr().as_str();
            let Some(patient) = k.patient_of(family, key) else {
                d.reject(key, format!("not a patient's {} key", family.name()));
                return;
            };
            match decode_sample(&sample) {
                Ok(message) => {
                    if let Err(kind) = take(patient, key, message) {
                        d.reject(key, format!("an unexpected {kind} message"));
                    }
                }
                Err(e) => d.reject(key, e),
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {wildcard}: {e}"))?;
    Ok(subscriber)
}
