//! The run's end, for the statistics: a patient hands its reports to the
//! collector on its own key (`aucmdp/<run>/handover/<patient>`, a query the
//! collector answers with how many of the patient's reports it holds) and
//! asks again until the answer says all of them, or its patience runs out.
//!
//! Reports are published as the steps happen, and one published while a
//! link is down (this agent's, the collector's, the router's) reaches
//! nobody: the router does not keep what it could not deliver, and a
//! collector whose link came back after the last step never hears it
//! again. The answered query is the delivery that is confirmed, so the
//! agent leaves only once the collector holds every report it made.
//!
//! It asks first with no report (most runs lose none) and hands every
//! report over, in chunks of [`HANDOVER_REPORTS`], only when the count
//! falls short.

use net::Drops;
use protocol::keys::Keys;
use protocol::wire::{Handover, Message, Report, HANDOVER_REPORTS};
use protocol::PatientId;
use std::time::Duration;
use zenoh::Session;

/// How long one query waits for the collector's answer.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);

/// The pause between two tries.
const RETRY_PAUSE: Duration = Duration::from_millis(200);

/// The collector did not confirm.
#[derive(Debug, thiserror::Error)]
#[error("the statistics collector did not confirm patient {patient}'s {reports} reports on {key} within {patience:?} ({})", match .held { Some(h) => format!("it last said it holds {h}"), None => "it never answered".to_string() })]
pub struct Unconfirmed {
    pub patient: PatientId,
    pub key: String,
    pub reports: u32,
    pub held: Option<u32>,
    pub patience: Duration,
}

/// Hands `reports` (all of `patient`'s, in step order) to the collector
/// until it says it holds as many, or `patience` passes. Returns how many
/// queries it took.
pub async fn hand_over(
    session: &Session,
    keys: &Keys,
    patient: PatientId,
    reports: &[Report],
    patience: Duration,
    drops: &Drops,
) -> Result<u32, Unconfirmed> {
    let key = keys.handover(patient);
    // The collector counts steps: a step twice here is one report there.
    let want = reports
        .iter()
        .map(|r| r.step)
        .collect::<std::collections::BTreeSet<u32>>()
        .len() as u32;
    // Nothing to confirm (a patient that took part in no step).
    if want == 0 {
        return Ok(0);
    }
    let deadline = tokio::time::Instant::now() + patience;
    let mut queries = 0u32;
    let mut last_held = None;
    // First a count alone; every report once the count falls short.
    let mut whole = false;
    loop {
        let chunks: Vec<&[Report]> = if whole && !reports.is_empty() {
            reports.chunks(HANDOVER_REPORTS).collect()
        } else {
            vec![&[]]
        };
        let mut held = None;
        for chunk in chunks {
            queries += 1;
            let handover = Handover {
                patient,
                reports: chunk.to_vec(),
            };
            held = ask(session, &key, patient, handover, drops).await;
            if held.is_none() {
                break;
            }
        }
        if let Some(h) = held {
            last_held = Some(h);
            if h >= want {
                return Ok(queries);
            }
            if !whole {
                tracing::info!(
                    "patient {patient}: the collector holds {h} of its {want} reports: handing them all over"
                );
            }
            whole = true;
        }
        if tokio::time::Instant::now() >= deadline {
            return Err(Unconfirmed {
                patient,
                key,
                reports: want,
                held: last_held,
                patience,
            });
        }
        tokio::time::sleep(RETRY_PAUSE).await;
    }
}

/// One query: the count the collector answers, or `None` if no valid
/// answer came in time.
async fn ask(
    session: &Session,
    key: &str,
    patient: PatientId,
    handover: Handover,
    drops: &Drops,
) -> Option<u32> {
    let bytes = match net::encode(&Message::Handover(handover)) {
        Ok(b) => b,
        Err(e) => {
            tracing::warn!("{e:#}");
            return None;
        }
    };
    let replies = match net::ask_all(session, key, bytes, ANSWER_TIMEOUT).await {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!("{e:#}");
            return None;
        }
    };
    let mut held = None;
    while let Some(reply) = net::next_reply(&replies).await {
        match reply {
            Ok(Message::Collected(c)) if c.patient == patient => {
                held = Some(held.map_or(c.held, |h: u32| h.max(c.held)));
            }
            Ok(Message::Collected(c)) => drops.reject(
                key,
                format!(
                    "a count of patient {}'s reports on patient {patient}'s key",
                    c.patient
                ),
            ),
            Ok(other) => drops.reject(
                key,
                format!("an unexpected {} message in a reply", other.name()),
            ),
            Err(e) => drops.reject(key, format!("a reply: {e}")),
        }
    }
    held
}
