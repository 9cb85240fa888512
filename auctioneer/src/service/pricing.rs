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
//! does not come in time (its agent away or silent, or its demand refused)
//! counts as nothing too, and the log names it, so that `scenario replay`
//! solves the same prices again (docs/network.md "Prices").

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
        if let Some(logged) = self.last_solve.as_ref().filter(|p| p.from == t) {
            let result = PriceRound {
                step: t,
                round: settings.rounds,
                prices: logged.clone(),
                last: true,
            };
            return Ok(put(&self.prices_pub, &Message::Prices(result)).await?);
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
        self.last_solve = Some(result.clone());
        let message = Message::Prices(PriceRound {
            step: t,
            round: settings.rounds,
            prices: result,
            last: true,
        });
        Ok(put(&self.prices_pub, &message).await?)
    }

    /// Whether `p`'s demand is part of step `t`'s solve: still in the run
    /// (not out for good, not discharged) and its own horizon not over.
    fn counts_in_prices(&self, p: PatientId, t: u32) -> bool {
        self.roster.is_in(p as usize) && !self.occupancy.has_ended(p, t)
    }

    /// One round: publishes `prices` and collects the demands of the
    /// patients it counts whose agent is there, until all came or the
    /// round's deadline passed.
    async fn price_round(
        &mut self,
        t: u32,
        round: u32,
        prices: &Prices,
    ) -> Result<BTreeMap<PatientId, Vec<f64>>, AuctioneerError> {
        let mut waiting: BTreeSet<PatientId> = (0..self.n as PatientId)
            .filter(|&p| self.counts_in_prices(p, t) && self.roster.present[p as usize])
            .collect();
        let message = Message::Prices(PriceRound {
            step: t,
            round,
            prices: prices.clone(),
            last: false,
        });
        put(&self.prices_pub, &message).await?;
        let mut demands = BTreeMap::new();
        let (start, offline) = (Instant::now(), self.offline);
        while !waiting.is_empty() {
            let deadline = self.deadline(start, offline, self.config.round_timeout);
            match self.next(Some(deadline)).await {
                super::steps::Wake::Moved => {}
                super::steps::Wake::Deadline => {
                    tracing::warn!(
                        "patients {waiting:?} silent past the deadline of step {t}'s price round {round}: counted as demanding nothing"
                    );
                    break;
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
                    Inbound::Left(p) => {
                        self.note(&Inbound::Left(p))?;
                        waiting.remove(&p);
                    }
                    Inbound::Report(p, report) => self.late_report(p, report)?,
                    Inbound::Failed(e) => return Err(e),
                    other => self.note(&other)?,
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
