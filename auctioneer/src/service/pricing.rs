//! The solve of the prices over the wire (`beliefs = "priced"`,
//! `protocol::prices`): before the bids of a step where the ward's settings
//! re-solve, the main task publishes each round's prices, collects every
//! patient's demand until the round's deadline, sums them in patient order
//! into the [`Tatonnement`] and moves the prices; after the last round it
//! logs the result (synced) and publishes it, and the patients bid from it.
//!
//! The round counts every patient still in the run whose own horizon goes
//! on, arrived or not, as the simulator does; a patient discharged counts
//! as demanding nothing (its own answer would be all zero). A demand that
//! does not come in time (its agent away past its allowance or silent, or
//! its demand refused) counts as nothing too, and the log names it, so
//! that `scenario replay` solves the same prices again (docs/network.md
//! "Prices"); a fault shorter than a round deadline loses no demand.

use super::error::{lock, AuctioneerError};
use super::inbound::Inbound;
use super::state::RunState;
use crate::journal::{PricesRecord, Record};
use net::put;
use protocol::prices::{validate_demand, Prices, Tatonnement};
use protocol::wire::{Demand, Message, PriceRound};
use protocol::PatientId;
use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

/// How long a price round, or a solve's result, waits after a patient is
/// back before it goes out again: the others back in that time hear the
/// same copy. Far below any round deadline.
pub(super) const RESEND_AFTER: std::time::Duration = std::time::Duration::from_millis(50);

impl RunState<'_> {
    /// Solves the prices before step `t`'s bids, where the ward's settings
    /// say so. A resumed auctioneer whose log holds step `t`'s solve
    /// publishes it again instead: the patients answered that solve's
    /// rounds already, and bid from its result.
    pub(super) async fn solve_prices(&mut self, t: u32) -> Result<(), AuctioneerError> {
        let Some(settings) = self.config.ward.priced else {
            return Ok(());
        };
        if !settings.resolves_at(t) {
            return Ok(());
        }
        if let Some(result) = self.solve_result(t) {
            return Ok(put(&self.prices_pub, &result).await?);
        }
        let ward = &self.config.ward;
        let copies = ward.all_copies();
        let mut tatonnement =
            Tatonnement::new(settings, t, ward.run_steps().saturating_sub(t), &copies);
        if let Some(previous) = &self.last_solve {
            tatonnement = tatonnement.starting_from(previous);
        }
        let mut missing = Vec::new();
        while !tatonnement.done() {
            let round = tatonnement.round();
            let prices = tatonnement.prices().clone();
            let demands = self.price_round(t, round, &prices).await?;
            for p in 0..self.n as PatientId {
                if !self.counts_in_prices(p, t) {
                    continue;
                }
                match demands.get(&p) {
                    Some(uses) => tatonnement.add(uses),
                    None => missing.push([p, round]),
                }
            }
            tatonnement.end_round();
        }
        let result = tatonnement.result();
        if !missing.is_empty() {
            tracing::warn!(
                "step {t}: the prices were solved without the demands [patient, round] {missing:?}, counted as nothing"
            );
        }
        lock(&self.open).log.write(
            &Record::Prices(PricesRecord {
                step: t,
                rounds: settings.rounds,
                prices: result.clone(),
                missing,
            }),
            true,
        )?;
        lock(&lock(&self.open).ledger).log_prices(result.clone());
        self.last_solve = Some(result);
        let message = self.solve_result(t).expect("the solve just made");
        Ok(put(&self.prices_pub, &message).await?)
    }

    /// The result of step `t`'s solve as it goes out, once it is made.
    fn solve_result(&self, t: u32) -> Option<Message> {
        let settings = self.config.ward.priced?;
        let prices = self.last_solve.as_ref().filter(|p| p.from == t)?;
        Some(Message::Prices(PriceRound {
            step: t,
            round: settings.rounds,
            prices: prices.clone(),
            last: true,
        }))
    }

    /// A patient back during the step whose solve's result already went
    /// out hears that result again: it went out once, and an agent whose
    /// link was down just then holds the step's announcement for it. (An
    /// agent that registers again takes it from the registration's
    /// history too, but the announcement may reach it first.) One copy
    /// goes out for all the patients back within [`RESEND_AFTER`] of the
    /// first ([`RunState::next`] sends it), not one each: a router's
    /// restart brings every patient back at once, and a result is as
    /// large as a round's prices.
    pub(super) fn result_again(&mut self, p: PatientId) {
        if self.solve_result(self.step).is_some() {
            tracing::info!(
                "patient {p} is back after step {}'s prices went out: they go out again",
                self.step
            );
            self.result_due
                .get_or_insert_with(|| tokio::time::Instant::now() + RESEND_AFTER);
        }
    }

    /// Sends the copy of the step's result [`result_again`] asked for.
    pub(super) async fn send_result_again(&mut self) -> Result<(), AuctioneerError> {
        self.result_due = None;
        if let Some(result) = self.solve_result(self.step) {
            put(&self.prices_pub, &result).await?;
        }
        Ok(())
    }

    /// Whether `p`'s demand is part of step `t`'s solve: still in the run
    /// (not out for good, not discharged) and its own horizon not over.
    fn counts_in_prices(&self, p: PatientId, t: u32) -> bool {
        self.roster.is_in(p as usize) && !self.occupancy.has_ended(p, t)
    }

    /// One round: publishes `prices` and collects the demands of the
    /// patients it counts, until all came or their deadlines passed. The
    /// blip rule of a step's rounds holds here too (docs/network.md
    /// "Failures"): a patient whose token went less than a round deadline
    /// ago is waited for until its allowance ends, and when it is back in
    /// time the round's prices go out again (one copy for all back within
    /// [`RESEND_AFTER`]), with a round deadline from then to answer them,
    /// so that a fault shorter than a round deadline changes no demand.
    async fn price_round(
        &mut self,
        t: u32,
        round: u32,
        prices: &Prices,
    ) -> Result<BTreeMap<PatientId, Vec<f64>>, AuctioneerError> {
        let mut waiting: BTreeSet<PatientId> = (0..self.n as PatientId)
            .filter(|&p| {
                let pi = p as usize;
                self.counts_in_prices(p, t)
                    && (self.roster.present[pi] || self.within_allowance(pi))
            })
            .collect();
        let message = Message::Prices(PriceRound {
            step: t,
            round,
            prices: prices.clone(),
            last: false,
        });
        put(&self.prices_pub, &message).await?;
        let mut demands = BTreeMap::new();
        let timeout = self.config.round_timeout;
        // When the round went out, and last went out again (for a patient
        // back in time), each with the outage time then.
        let (start, offline) = (Instant::now(), self.offline);
        let mut again: Option<(Instant, std::time::Duration)> = None;
        // When the round goes out again for the patients back since it
        // last went out: one copy for all who come back close together (a
        // router's restart brings every patient back, each twice: its
        // token, then its registration), not one each.
        let mut resend: Option<tokio::time::Instant> = None;
        while !waiting.is_empty() {
            let round_ends = match again {
                Some((at, off)) => self
                    .deadline(start, offline, timeout)
                    .max(self.deadline(at, off, timeout)),
                None => self.deadline(start, offline, timeout),
            };
            let allowance_ends = waiting
                .iter()
                .filter(|&&p| !self.roster.present[p as usize])
                .filter_map(|&p| self.roster.absent_since[p as usize])
                .map(|since| tokio::time::Instant::from_std(since + timeout))
                .min();
            // Past the round's own deadline, only the allowances are left
            // to wait out.
            let deadline = match allowance_ends {
                Some(a) if tokio::time::Instant::now() >= round_ends => a,
                Some(a) => a.min(round_ends),
                None => round_ends,
            };
            let deadline = resend.map_or(deadline, |r| r.min(deadline));
            match self.next(Some(deadline)).await {
                super::steps::Wake::Moved => {}
                // A copy due goes out before anyone is given up: a patient
                // back after the round's own deadline (within its
                // allowance) is waited for a round deadline from the copy.
                super::steps::Wake::Deadline if resend.is_some() => {
                    resend = None;
                    put(&self.prices_pub, &message).await?;
                    again = Some((Instant::now(), self.offline));
                }
                super::steps::Wake::Deadline => {
                    let past_round = tokio::time::Instant::now() >= round_ends;
                    let given_up: Vec<PatientId> = waiting
                        .iter()
                        .copied()
                        .filter(|&p| {
                            let pi = p as usize;
                            if self.roster.present[pi] {
                                past_round
                            } else {
                                !self.within_allowance(pi)
                            }
                        })
                        .collect();
                    if !given_up.is_empty() {
                        tracing::warn!(
                            "patients {given_up:?} silent past the deadline of step {t}'s price round {round}, or away past their allowance: counted as demanding nothing"
                        );
                    }
                    for p in given_up {
                        waiting.remove(&p);
                    }
                }
                super::steps::Wake::Closed => {
                    return Err(AuctioneerError::Zenoh(anyhow::anyhow!(
                        "the subscribers closed during step {t}'s prices"
                    )))
                }
                super::steps::Wake::Event(inbound) => match inbound {
                    Inbound::Demand(p, d) => {
                        if let Some(uses) = self.take_demand(t, round, prices, p, d) {
                            if waiting.remove(&p) {
                                demands.insert(p, uses);
                            } else {
                                self.drops.ignore(
                                    &self.keys.demand(p),
                                    "a demand not waited for (a copy, or of a patient not counted)",
                                );
                            }
                        }
                    }
                    Inbound::Report(p, report) => self.late_report(p, report)?,
                    Inbound::Failed(e) => return Err(e),
                    other => {
                        // A token's coming or going, or a registration:
                        // one gone stays waited for within its allowance;
                        // one back in time hears the round again (its
                        // first copy may have gone out while its link was
                        // down).
                        let back = match other {
                            Inbound::Joined(p) | Inbound::Registered(p) => Some(p),
                            _ => None,
                        };
                        self.note(&other)?;
                        if let Some(p) = back
                            .filter(|&p| waiting.contains(&p) && self.roster.present[p as usize])
                        {
                            tracing::info!(
                                "patient {p} is back during step {t}'s price round {round}: the round's prices go out again"
                            );
                            resend
                                .get_or_insert_with(|| tokio::time::Instant::now() + RESEND_AFTER);
                        }
                    }
                },
            }
        }
        Ok(demands)
    }

    /// `p`'s demand for step `t`'s round `round`, if it is one: of its own
    /// key, of this round, and of the round's shape, each use in `[0, 1]`.
    /// A forged or malformed demand is dropped (and counted), a late one
    /// ignored.
    fn take_demand(
        &self,
        t: u32,
        round: u32,
        prices: &Prices,
        p: PatientId,
        d: Demand,
    ) -> Option<Vec<f64>> {
        let key = self.keys.demand(p);
        if d.patient != p || p as usize >= self.n {
            self.drops.reject(
                &key,
                format!("a demand of patient {} on patient {p}'s key", d.patient),
            );
            return None;
        }
        if (d.step, d.round) != (t, round) {
            self.drops.ignore(
                &key,
                format!(
                    "a demand for step {} round {}, not the round under way (step {t} round {round})",
                    d.step, d.round
                ),
            );
            return None;
        }
        if let Err(e) = validate_demand(prices, &d.uses) {
            self.drops.reject(&key, format!("a demand refused: {e}"));
            return None;
        }
        Some(d.uses)
    }
}
