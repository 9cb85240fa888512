//! The statistics collector: subscribes to every agent's reports and sums
//! each patient's rewards in step order, exactly as the in-process simulator
//! does, so that the totals are equal to the last bit.
//!
//! It declares the liveliness token `aucmdp/<run>/live/collector` after its
//! subscriber; an auctioneer started with `wait_collector` does not begin the
//! run before it sees that token, so no report can be published before the
//! collector listens. A report published while a link is down reaches
//! nobody, so the subscriber alone can lose some: at the run's end every
//! agent hands its reports over on its own key
//! (`aucmdp/<run>/handover/<patient>`, a query this collector answers with
//! how many of that patient's reports it holds) and leaves only once the
//! answer says all of them.

use crate::sim::simulate::{PatientStep, TrialOutcome};
use agent::StepOutcome;
use net::{decode_payload, decode_sample, Drops};
use protocol::keys::{Family, Keys};
use protocol::ward::Ward;
use protocol::wire::{Collected, Message, Report};
use protocol::{Grant, PatientId};
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use zenoh::{Session, Wait};

/// Reports received so far, by patient then step.
type Book = BTreeMap<PatientId, BTreeMap<u32, Report>>;

/// The book and the one rule for what goes in it, shared by the report
/// subscriber and the handover queryable.
#[derive(Clone)]
struct Shelf {
    book: Arc<Mutex<Book>>,
    ward: Ward,
}

impl Shelf {
    /// Takes `report`, heard on patient `patient`'s key: a report of
    /// another patient, or of a step outside the patient's own horizon, is
    /// refused, so the book stays bounded whatever a peer sends; the first
    /// report of a step stays.
    fn take(&self, patient: PatientId, report: Report) -> Result<(), String> {
        if report.patient != patient {
            return Err(format!(
                "a report of patient {} on patient {patient}'s key",
                report.patient
            ));
        }
        if !self.ward.is_due(patient, report.step) {
            return Err(format!(
                "a report of patient {patient} for step {}, outside the run ({} patients, each {} steps from its arrival)",
                report.step, self.ward.patients, self.ward.horizon
            ));
        }
        let mut book = self.book.lock().unwrap_or_else(|p| p.into_inner());
        book.entry(patient)
            .or_default()
            .entry(report.step)
            .or_insert(report);
        Ok(())
    }

    /// How many of `patient`'s reports the book holds.
    fn held(&self, patient: PatientId) -> u32 {
        let book = self.book.lock().unwrap_or_else(|p| p.into_inner());
        book.get(&patient).map_or(0, |r| r.len() as u32)
    }
}

/// A running collector. Dropping it stops collecting.
#[derive(Debug)]
pub struct Collector {
    book: Arc<Mutex<Book>>,
    /// Each patient's arrival step, and the horizon of its own: a patient
    /// reports the steps `arrival .. arrival + horizon` (until discharged).
    arrivals: Vec<u32>,
    horizon: u32,
    drops: Arc<Drops>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    _handovers: zenoh::query::Queryable<()>,
    _token: zenoh::liveliness::LivelinessToken,
}

/// What the reports add up to.
#[derive(Clone, Debug, PartialEq)]
pub struct Totals {
    /// Each patient's total reward, summed in step order.
    pub rewards: Vec<f64>,
    /// Patients some of whose steps have no report, with the first missing
    /// step: a patient whose process died, or a lost report.
    pub gaps: Vec<(PatientId, u32)>,
    /// The reports summed, in step then patient order.
    pub reports: Vec<Report>,
}

impl Collector {
    /// Starts collecting the reports of the ward's patients, each over the
    /// steps of its own horizon; a report outside them is dropped, so the
    /// book stays bounded whatever a peer sends.
    pub async fn start(session: &Session, keys: &Keys, ward: &Ward) -> anyhow::Result<Collector> {
        let patients = ward.patients;
        let arrivals: Vec<u32> = (0..patients).map(|p| ward.arrival_of(p)).collect();
        let horizon = ward.horizon;
        let book: Arc<Mutex<Book>> = Arc::default();
        let drops: Arc<Drops> = Arc::default();
        let shelf = Shelf {
            book: book.clone(),
            ward: ward.clone(),
        };
        let (s, d, k) = (shelf.clone(), drops.clone(), keys.clone());
        let subscriber = session
            .declare_subscriber(keys.reports())
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                let Some(patient) = k.patient_of(Family::Report, key) else {
                    d.reject(key, "not a patient's report key");
                    return;
                };
                match decode_sample(&sample) {
                    Ok(Message::Report(r)) => {
                        if let Err(why) = s.take(patient, r) {
                            d.reject(key, why);
                        }
                    }
                    Ok(other) => d.reject(key, format!("an unexpected {} message", other.name())),
                    Err(e) => d.reject(key, e),
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.reports()))?;
        let (s, d, k) = (shelf, drops.clone(), keys.clone());
        let handovers = session
            .declare_queryable(keys.handovers())
            .callback(move |query| {
                let key = query.key_expr().as_str();
                let Some(patient) = k.patient_of(Family::Handover, key) else {
                    d.reject(key, "not a patient's handover key");
                    return;
                };
                let handover = match query.payload().map(decode_payload) {
                    Some(Ok(Message::Handover(h))) if h.patient == patient => h,
                    Some(Ok(Message::Handover(h))) => {
                        d.reject(
                            key,
                            format!(
                                "a handover of patient {} on patient {patient}'s key",
                                h.patient
                            ),
                        );
                        return;
                    }
                    Some(Ok(other)) => {
                        d.reject(key, format!("an unexpected {} message", other.name()));
                        return;
                    }
                    Some(Err(e)) => {
                        d.reject(key, e);
                        return;
                    }
                    None => {
                        d.reject(key, "a handover without a payload");
                        return;
                    }
                };
                for r in handover.reports {
                    if let Err(why) = s.take(patient, r) {
                        d.reject(key, why);
                    }
                }
                let held = s.held(patient);
                match net::encode(&Message::Collected(Collected { patient, held })) {
                    Ok(bytes) => {
                        if let Err(e) = query.reply(query.key_expr().clone(), bytes).wait() {
                            tracing::warn!("answering a handover on {key}: {e}");
                        }
                    }
                    Err(e) => tracing::warn!("{e:#}"),
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("declaring {}: {e}", keys.handovers()))?;
        let token = session
            .liveliness()
            .declare_token(keys.collector_token())
            .await
            .map_err(|e| anyhow::anyhow!("declaring {}: {e}", keys.collector_token()))?;
        Ok(Collector {
            book,
            arrivals,
            horizon,
            drops,
            _subscriber: subscriber,
            _handovers: handovers,
            _token: token,
        })
    }

    /// The totals for `n_patients` over the run's first `steps` steps. A
    /// patient reports from its arrival to the end of its own horizon, and
    /// its reports end at its discharge (it earns nothing after), so a gap
    /// is a step of that window before `steps` with no report from a
    /// patient not yet discharged.
    pub fn totals(&self, n_patients: usize, steps: u32) -> Totals {
        let book = match self.book.lock() {
            Ok(b) => b.clone(),
            Err(p) => p.into_inner().clone(),
        };
        let mut rewards = vec![0.0; n_patients];
        let mut gaps = Vec::new();
        let mut reports_used = Vec::new();
        for (i, total) in rewards.iter_mut().enumerate() {
            let patient = i as PatientId;
            let empty = BTreeMap::new();
            let reports = book.get(&patient).unwrap_or(&empty);
            let arrival = self.arrivals.get(i).copied().unwrap_or(0);
            let end = steps.min(arrival.saturating_add(self.horizon));
            for t in arrival..end {
                match reports.get(&t) {
                    Some(r) => {
                        *total += r.reward;
                        reports_used.push(r.clone());
                        if r.discharged {
                            break;
                        }
                    }
                    None => {
                        gaps.push((patient, t));
                        break;
                    }
                }
            }
        }
        reports_used.sort_by_key(|r| (r.step, r.patient));
        Totals {
            rewards,
            gaps,
            reports: reports_used,
        }
    }

    pub fn dropped(&self) -> u64 {
        self.drops.dropped()
    }
}

impl Totals {
    /// The trial these totals and the log's `allocations` make: each
    /// patient's rewards, every grant, and every reported step, marked
    /// granted where the log granted that patient in that step.
    pub fn outcome(self, allocations: Vec<(u32, Grant)>) -> TrialOutcome {
        let trace = self
            .reports
            .iter()
            .map(|r| PatientStep {
                step: r.step,
                patient: r.patient,
                granted: allocations
                    .iter()
                    .any(|(t, g)| *t == r.step && g.patient == r.patient),
                outcome: StepOutcome {
                    reward: r.reward,
                    health: r.health,
                    discharged: r.discharged,
                },
            })
            .collect();
        TrialOutcome {
            rewards: self.rewards,
            allocations,
            trace,
        }
    }
}
