//! The main task's loop: the join phase (or, resuming, the rejoin), each
//! step's rounds (driven by the bid callback through [`OpenStep`], and here
//! at deadlines and departures), the reports, the grace period of absent
//! patients, and the linger after the finish.
//!
//! [`OpenStep`]: super::open_step::OpenStep

use super::error::{lock, AuctioneerError};
use super::inbound::Inbound;
use super::open_step::StepOutcome;
use super::state::RunState;
use super::summary::RunSummary;
use crate::journal::{FinishRecord, Record};
use net::put;
use protocol::wire::{Message, Report};
use protocol::PatientId;
use std::collections::BTreeSet;
use std::time::{Duration, Instant};

/// What [`RunState::next`] woke for.
pub(super) enum Wake {
    Event(Inbound),
    Deadline,
    /// This process's outage moved the deadlines on.
    Moved,
    /// Every subscriber is gone.
    Closed,
}

impl RunState<'_> {
    /// Applies a token's coming or going; answers and reports go to the
    /// caller.
    pub(super) fn note(&mut self, inbound: &Inbound) -> Result<(), AuctioneerError> {
        match *inbound {
            Inbound::Joined(p) => {
                let pi = p as usize;
                if pi >= self.n {
                    self.drops
                        .reject(&self.keys.agent_token(p), "a token for an unknown patient");
                } else {
                    self.roster.token[pi] = true;
                    // A token before its registration (an agent that
                    // outlived this process registers again once it sees
                    // the new auctioneer): admitted when it registers.
                    if lock(&self.registry).is_registered(p) {
                        self.admit(p)?;
                    }
                }
            }
            Inbound::Registered(p) => {
                if self.roster.token.get(p as usize).copied().unwrap_or(false) {
                    self.admit(p)?;
                }
            }
            Inbound::Left(p) => {
                let pi = p as usize;
                if let Some(t) = self.roster.token.get_mut(pi) {
                    *t = false;
                }
                if pi < self.n && self.roster.present[pi] {
                    self.roster.present[pi] = false;
                    lock(&self.registry).set_present(p, false);
                    if self.roster.is_in(pi) {
                        self.roster.absent_since[pi] = Some(self.clock());
                        // The step under way waits for it, for at most a
                        // round deadline (its allowance): a blip costs it
                        // nothing.
                        let round = {
                            let mut open = lock(&self.open);
                            open.went(p);
                            open.machine.round()
                        };
                        tracing::warn!(
                            "patient {p} went away at step {} round {round}: waited for for at most {:?}, then absent for at most {:?}",
                            self.step,
                            self.config.round_timeout,
                            self.config.grace
                        );
                        self.record(Record::Absent {
                            patient: p,
                            step: self.step,
                            round,
                        })?;
                    } else if self.roster.departed[pi].is_none() {
                        // Discharged: it takes part in nothing more, but
                        // its agent still has to hear the finish, hand its
                        // reports over and say its farewell: the linger
                        // waits for it for its grace period.
                        self.roster.absent_since[pi] = Some(self.clock());
                    }
                }
            }
            Inbound::CollectorJoined => self.roster.collector = true,
            // A round of the prices takes its demands itself: one here
            // came after its round.
            Inbound::Demand(p, _) => self
                .drops
                .ignore(&self.keys.demand(p), "a demand after its round"),
            Inbound::Report(..)
            | Inbound::StepDone
            | Inbound::Failed(_)
            | Inbound::Farewell(_)
            | Inbound::RouterLost
            | Inbound::RouterBack => {}
        }
        self.publish_status();
        Ok(())
    }

    /// A registered patient whose token is there takes part (again).
    fn admit(&mut self, p: PatientId) -> Result<(), AuctioneerError> {
        let pi = p as usize;
        self.roster.present[pi] = true;
        lock(&self.registry).set_present(p, true);
        if !self.roster.joined[pi] {
            self.roster.joined[pi] = true;
            tracing::info!("patient {p} joined");
        }
        if self.roster.absent_since[pi].take().is_some() && self.roster.is_in(pi) {
            tracing::info!("patient {p} is back at step {}", self.step);
            self.record(Record::Back {
                patient: p,
                step: self.step,
            })?;
            self.result_again(p);
        }
        // Back in time for the step under way: it hears the open round
        // again.
        lock(&self.open).came_back(p)
    }

    /// The patients' clock: it stands still while this process has no
    /// router.
    fn clock(&self) -> Instant {
        self.outage.clock(Instant::now())
    }

    /// Whether `p`, away, may still come back in time for a step: its
    /// token went less than a round deadline ago.
    pub(super) fn within_allowance(&self, p: usize) -> bool {
        self.roster.absent_since[p].is_some_and(|since| {
            self.clock().saturating_duration_since(since) < self.config.round_timeout
        })
    }

    /// The deadlines move on by `d` (an outage of this process's own).
    fn shift(&mut self, d: Duration) {
        if d.is_zero() {
            return;
        }
        self.offline += d;
        for since in self.roster.absent_since.iter_mut().flatten() {
            *since += d;
        }
        lock(&self.open).round_opened += d;
    }

    /// When a wait of `timeout` that began at `start`, when
    /// [`offline`](Self::offline) was `offline`, ends.
    pub(super) fn deadline(
        &self,
        start: Instant,
        offline: Duration,
        timeout: Duration,
    ) -> tokio::time::Instant {
        tokio::time::Instant::from_std(start + timeout + self.offline.saturating_sub(offline))
    }

    /// The next inbound message, or `deadline`. This process's own
    /// outages are taken here: while the patients' clock stands still the
    /// deadline does not run, and [`Wake::Moved`] says the deadlines moved
    /// on (compute them again).
    pub(super) async fn next(&mut self, deadline: Option<tokio::time::Instant>) -> Wake {
        loop {
            let until = if self.outage.holds() {
                self.outage.wake().map(tokio::time::Instant::from_std)
            } else {
                // A solve's result due to go out again wakes it too.
                match (deadline, self.result_due) {
                    (Some(d), Some(r)) => Some(d.min(r)),
                    (d, r) => d.or(r),
                }
            };
            let got = match until {
                Some(until) => tokio::time::timeout_at(until, self.rx.recv()).await,
                None => Ok(self.rx.recv().await),
            };
            match got {
                Ok(Some(Inbound::RouterLost)) => {
                    tracing::warn!(
                        "step {}: this process lost its router: no deadline runs against the patients until it is back (for at most {:?})",
                        self.step,
                        self.config.grace
                    );
                    self.outage.lost(Instant::now());
                }
                Ok(Some(Inbound::RouterBack)) => {
                    let d = self.outage.back(Instant::now());
                    tracing::info!(
                        "step {}: the router is back after {d:?}: the patients' deadlines move on by as much",
                        self.step
                    );
                    self.shift(d);
                    return Wake::Moved;
                }
                Ok(Some(inbound)) => return Wake::Event(inbound),
                Ok(None) => return Wake::Closed,
                Err(_) if self.outage.holds() => {
                    let d = self.outage.tick(Instant::now());
                    tracing::warn!(
                        "step {}: no router for longer than the grace period ({:?}): the patients' deadlines run again",
                        self.step,
                        self.config.grace
                    );
                    self.shift(d);
                    return Wake::Moved;
                }
                Err(_)
                    if self
                        .result_due
                        .is_some_and(|r| tokio::time::Instant::now() >= r) =>
                {
                    if let Err(e) = self.send_result_again().await {
                        return Wake::Event(Inbound::Failed(e));
                    }
                }
                Err(_) => return Wake::Deadline,
            }
        }
    }

    /// Patients away for longer than the grace period are out for good.
    fn expire(&mut self) -> Result<(), AuctioneerError> {
        let now = self.clock();
        for p in 0..self.n {
            let expired = self.roster.absent_since[p]
                .is_some_and(|since| now.saturating_duration_since(since) >= self.config.grace);
            // A token already back (its registration on the way) is not
            // a patient gone.
            if expired && self.roster.is_in(p) && !self.roster.token[p] {
                self.depart(p as PatientId)?;
            }
        }
        Ok(())
    }

    fn depart(&mut self, p: PatientId) -> Result<(), AuctioneerError> {
        let pi = p as usize;
        {
            let mut open = lock(&self.open);
            if open.away.contains(&p) {
                open.withdraw(p)?;
            }
        }
        self.roster.absent_since[pi] = None;
        self.roster.departed[pi] = Some(self.step);
        lock(&self.registry).depart(p, self.step);
        self.departed.push((p, self.step));
        tracing::warn!(
            "patient {p} away for longer than the grace period ({:?}): out for good at step {}",
            self.config.grace,
            self.step
        );
        self.record(Record::Departed {
            patient: p,
            step: self.step,
        })?;
        self.publish_status();
        Ok(())
    }

    /// The first join: every patient arriving at step 0 (on the paper's
    /// ward, docs/model.md §1.3, every patient) registers and declares its token before step 0.
    pub(super) async fn join(&mut self) -> Result<(), AuctioneerError> {
        self.join_by(0, false).await?;
        tracing::info!(
            "all {} agents arriving at step 0 joined run {}",
            (0..self.n)
                .filter(|&p| self.occupancy.arrival(p as PatientId) == 0)
                .count(),
            self.config.ward.run
        );
        lock(&self.status).phase = "running".to_string();
        Ok(())
    }

    /// Patients still in the run that have arrived by step `t` and never
    /// joined this process.
    fn unjoined_by(&self, t: u32) -> Vec<PatientId> {
        // Under priced beliefs every patient answers every solve from
        // step 0, arrived or not, as in the simulator: all join first.
        let priced = self.config.ward.priced.is_some();
        (0..self.n)
            .filter(|&p| {
                !self.roster.joined[p]
                    && self.roster.is_in(p)
                    && (self.occupancy.arrival(p as PatientId) <= t || priced)
                    && !self.occupancy.has_ended(p as PatientId, t)
            })
            .map(|p| p as PatientId)
            .collect()
    }

    /// Waits until every patient arriving by step `t` has registered and
    /// declared its token (and, with `wait_collector`, the collector's),
    /// for at most the join timeout: registration is open for the whole
    /// run, and a patient takes part from its arrival step.
    /// Mid-run (`mid_run`), a patient that has not joined by the timeout is
    /// out for good; at the first join, the run fails naming the missing.
    async fn join_by(&mut self, t: u32, mid_run: bool) -> Result<(), AuctioneerError> {
        let (start, offline) = (Instant::now(), self.offline);
        loop {
            let all = self.unjoined_by(t).is_empty();
            // The collector is waited for at the first join only (a resumed
            // run waits for it in `rejoin`, for the grace period).
            if all && (mid_run || self.roster.collector || !self.config.wait_collector) {
                break;
            }
            let deadline = self.deadline(start, offline, self.config.join_timeout);
            match self.next(Some(deadline)).await {
                Wake::Moved => {}
                Wake::Deadline if mid_run => {
                    // A later patient that does not come is out for good
                    // (as a patient away past the grace period), and the
                    // others' run goes on.
                    for p in self.unjoined_by(t) {
                        tracing::warn!(
                            "patient {p}, due by step {t}, did not register within the join timeout ({:?})",
                            self.config.join_timeout
                        );
                        self.depart(p)?;
                    }
                    break;
                }
                Wake::Deadline | Wake::Closed => {
                    let patients = self.unjoined_by(t);
                    let collector = if self.config.wait_collector && !self.roster.collector {
                        ", and the statistics collector had not joined"
                    } else {
                        ""
                    };
                    return Err(AuctioneerError::JoinTimeout {
                        seconds: self.config.join_timeout.as_secs(),
                        missing: patients.len(),
                        expected: self.n as u32,
                        patients,
                        collector,
                    });
                }
                Wake::Event(inbound) => match inbound {
                    Inbound::Report(p, report) if t > 0 => self.late_report(p, report)?,
                    Inbound::Report(p, _) => self
                        .drops
                        .ignore(&self.keys.report(p), "a report before the run"),
                    Inbound::Failed(e) => return Err(e),
                    other => self.note(&other)?,
                },
            }
        }
        Ok(())
    }

    /// A resumed run: waits, for at most the grace period, for every
    /// patient still in the run to register again; those that do not are
    /// out for good.
    pub(super) async fn rejoin(&mut self) -> Result<(), AuctioneerError> {
        let (start, offline) = (Instant::now(), self.offline);
        loop {
            // Patients that arrive at this step or later join at their
            // arrival step (`join_by`, with the join timeout); those whose
            // own horizon is over have nothing to do.
            let step = self.step;
            let waiting: Vec<usize> = (0..self.n)
                .filter(|&p| {
                    self.roster.is_in(p)
                        && !self.roster.present[p]
                        && self.occupancy.arrival(p as PatientId) < step
                        && !self.occupancy.has_ended(p as PatientId, step)
                })
                .collect();
            if waiting.is_empty() && (self.roster.collector || !self.config.wait_collector) {
                break;
            }
            let deadline = self.deadline(start, offline, self.config.grace);
            match self.next(Some(deadline)).await {
                Wake::Moved => {}
                Wake::Deadline | Wake::Closed => {
                    for p in waiting {
                        self.depart(p as PatientId)?;
                    }
                    break;
                }
                Wake::Event(Inbound::Report(p, report)) => self.late_report(p, report)?,
                Wake::Event(other) => self.note(&other)?,
            }
        }
        tracing::info!(
            "run {} resumed at step {} with {} patients",
            self.config.ward.run,
            self.step,
            self.roster.active().len()
        );
        lock(&self.status).phase = "running".to_string();
        Ok(())
    }

    /// Whether `p` takes part in step `t`'s rounds: active (registered,
    /// its token there, still in the run), due (arrived, within its own
    /// horizon) and not busy with a use of several steps.
    fn takes_part(&self, p: PatientId, t: u32) -> bool {
        self.occupancy.is_due(p, t) && !self.occupancy.is_busy(p, t)
    }

    /// The active patients due at step `t` (busy or not): those whose
    /// process moves through the step and reports it.
    fn stepping(&self, t: u32) -> BTreeSet<PatientId> {
        let mut active = self.roster.active();
        active.retain(|&p| self.occupancy.is_due(p, t));
        active
    }

    /// The patients away at step `t` who may still come back in time for
    /// it (their allowance runs) and would take part.
    fn away_in_time(&self, t: u32) -> BTreeSet<PatientId> {
        (0..self.n)
            .filter(|&p| {
                self.roster.is_in(p)
                    && !self.roster.present[p]
                    && self.within_allowance(p)
                    && self.takes_part(p as PatientId, t)
            })
            .map(|p| p as PatientId)
            .collect()
    }

    /// Before a step: patients away past the grace period go; patients
    /// arriving by this step join; while nobody due can take part but some
    /// are only away (a router restarting, this process's own link down),
    /// waits for them. `false`: nobody is left, now or later (every
    /// patient discharged, out for good or past its own horizon).
    async fn wait_for_someone(&mut self) -> Result<bool, AuctioneerError> {
        let mut said = false;
        let t = self.step;
        loop {
            self.expire()?;
            self.join_by(t, true).await?;
            // A step starts with someone there; those away in time join
            // it (`run_step`), so a blip delays nothing it would not.
            if !self.stepping(t).is_empty() {
                return Ok(true);
            }
            let absent: Vec<PatientId> = self
                .roster
                .absent()
                .into_iter()
                .filter(|&p| self.occupancy.is_due(p, t))
                .collect();
            if absent.is_empty() {
                // Nobody due at all: an empty step if anyone is still to
                // come or to go on, else the end of the run.
                return Ok((0..self.n).any(|p| {
                    self.roster.is_in(p) && !self.occupancy.has_ended(p as PatientId, t)
                }));
            }
            let Some(earliest) = absent
                .iter()
                .filter_map(|&p| self.roster.absent_since[p as usize])
                .min()
            else {
                return Ok(false);
            };
            if !std::mem::replace(&mut said, true) {
                tracing::warn!(
                    "step {}: every patient still in the run is away ({absent:?}): waiting",
                    self.step
                );
            }
            let deadline = tokio::time::Instant::from_std(earliest + self.config.grace);
            match self.next(Some(deadline)).await {
                Wake::Moved | Wake::Deadline => {}
                Wake::Closed => {
                    return Err(AuctioneerError::Zenoh(anyhow::anyhow!(
                        "the subscribers closed at step {}",
                        self.step
                    )))
                }
                Wake::Event(Inbound::Report(p, report)) => self.late_report(p, report)?,
                Wake::Event(Inbound::Failed(e)) => return Err(e),
                Wake::Event(other) => self.note(&other)?,
            }
        }
    }

    /// Runs step `t`'s rounds until its allocation is published: announces
    /// the first round, then waits while the bid callback drives the
    /// rounds. The step takes the active patients and those away who may
    /// still come back in time; it is not allocated while one of them is
    /// away. A patient away for a round deadline (by the patients' clock)
    /// is withdrawn from the step; at a round's deadline the patients
    /// there that it still waits for are taken as resigned for the round
    /// (`silent`), and the main task drives the round on.
    async fn run_step(&mut self, t: u32) -> Result<StepOutcome, AuctioneerError> {
        let mut active = self.roster.active();
        active.retain(|&p| self.takes_part(p, t));
        let away = self.away_in_time(t);
        active.extend(away.iter().copied());
        let roster = &self.roster;
        let free = self.occupancy.free(t, |p| {
            roster.departed[p as usize].is_none() && !roster.discharged[p as usize]
        });
        let announce = lock(&self.open).open(t, active, away, &free);
        self.publish_status();
        let announce_pub = lock(&self.open).announce_pub.clone();
        put(&announce_pub, &Message::Announce(announce)).await?;
        // Nobody to wait for (every patient due is busy, or nobody is
        // due): the step is decided at once.
        lock(&self.open).advance_if_complete()?;
        loop {
            let (round_ends, round, away, heard_again) = {
                let mut open = lock(&self.open);
                if let Some(outcome) = open.outcome.take() {
                    return Ok(outcome);
                }
                (
                    open.round_opened + self.config.round_timeout,
                    open.machine.round(),
                    open.away.clone(),
                    open.heard_again.values().max().copied(),
                )
            };
            let allowance_ends = away
                .iter()
                .filter_map(|&p| self.roster.absent_since[p as usize])
                .map(|since| since + self.config.round_timeout)
                .min();
            // Past the round's own deadline (and that of the patients who
            // heard it again), only the allowances are left to wait out.
            let answers_due = heard_again.map_or(round_ends, |at| {
                round_ends.max(at + self.config.round_timeout)
            });
            let deadline = match allowance_ends {
                Some(a) if Instant::now() >= answers_due => a,
                Some(a) => a.min(answers_due),
                None => answers_due,
            };
            let inbound = match self
                .next(Some(tokio::time::Instant::from_std(deadline)))
                .await
            {
                Wake::Event(inbound) => inbound,
                Wake::Moved => continue,
                Wake::Closed => {
                    return Err(AuctioneerError::Zenoh(anyhow::anyhow!(
                        "the subscribers closed during step {t}"
                    )))
                }
                Wake::Deadline => {
                    self.deadline_passed(t, round, &away)?;
                    continue;
                }
            };
            match inbound {
                Inbound::StepDone => {}
                Inbound::Failed(e) => return Err(e),
                // The allocation goes out from the bid callback, so a fast
                // agent's report of this step can come before the main task
                // hears that the step is done: once the allocation is out,
                // the first such report of each patient is kept for the
                // step's report collection. Anything else is late.
                Inbound::Report(p, report)
                    if report.step == t
                        && report.patient == p
                        && (p as usize) < self.n
                        && !lock(&self.open).machine.is_open()
                        && !self.early_reports.iter().any(|(q, _)| *q == p) =>
                {
                    self.early_reports.push((p, report))
                }
                Inbound::Report(p, report) => self.late_report(p, report)?,
                other => self.note(&other)?,
            }
        }
    }

    /// A deadline of step `t`'s round `round` passed: patients of `away`
    /// whose allowance is over are withdrawn from the step, and if the
    /// round's own deadline passed, the patients there that it still
    /// waits for are resigned for the round.
    fn deadline_passed(
        &mut self,
        t: u32,
        round: u32,
        away: &BTreeSet<PatientId>,
    ) -> Result<(), AuctioneerError> {
        for &p in away {
            if self.within_allowance(p as usize) {
                continue;
            }
            let withdrawn_at = {
                let mut open = lock(&self.open);
                // Back or withdrawn meanwhile, by the callback's round.
                if !open.away.contains(&p) {
                    continue;
                }
                open.withdraw(p)?
            };
            tracing::warn!(
                "patient {p} did not come back within a round deadline ({:?}): withdrawn from step {t} at round {withdrawn_at}",
                self.config.round_timeout
            );
        }
        let silent = {
            let mut open = lock(&self.open);
            // The callback may have moved on to another round.
            if !open.machine.is_open()
                || open.machine.round() != round
                || Instant::now() < open.round_opened + self.config.round_timeout
            {
                return Ok(());
            }
            // A patient that heard the round again has a round deadline
            // from then.
            let now = Instant::now();
            let timeout = self.config.round_timeout;
            let silent: Vec<PatientId> = open
                .machine
                .waiting()
                .into_iter()
                .filter(|p| {
                    !open.away.contains(p)
                        && open
                            .heard_again
                            .get(p)
                            .is_none_or(|&at| now >= at + timeout)
                })
                .collect();
            for &p in &silent {
                open.machine.give_up(p);
                open.participation.silent.push([p, round]);
            }
            open.advance_if_complete()?;
            silent
        };
        for p in silent {
            tracing::warn!(
                "patient {p} silent past the deadline of step {t} round {round}: resigned for the round"
            );
        }
        Ok(())
    }

    /// A report that arrived outside its step's collection still counts
    /// for discharge (a rejoined agent republishes the reports of the steps
    /// it replayed).
    pub(super) fn late_report(
        &mut self,
        p: PatientId,
        report: Report,
    ) -> Result<(), AuctioneerError> {
        let key = self.keys.report(p);
        if report.patient != p || p as usize >= self.n {
            self.drops.reject(&key, "a report of another patient");
            return Ok(());
        }
        let logged = lock(&lock(&self.open).ledger).logged();
        if report.step >= logged {
            self.drops.reject(
                &key,
                format!("a report of step {}, not yet made", report.step),
            );
            return Ok(());
        }
        if report.discharged {
            self.discharge(p, report.step)?;
        }
        self.drops.ignore(&key, "a report after its step");
        Ok(())
    }

    fn discharge(&mut self, p: PatientId, step: u32) -> Result<(), AuctioneerError> {
        let pi = p as usize;
        // A patient out for good stays out; and no patient is discharged
        // while a use of its goes on (discharge needs every position had):
        // such a report is forged, and dropped.
        if self.roster.departed[pi].is_some() {
            self.drops.reject(
                &self.keys.report(p),
                "a discharge of a patient out for good",
            );
            return Ok(());
        }
        if self.occupancy.is_busy(p, step.saturating_add(1)) {
            self.drops.reject(
                &self.keys.report(p),
                format!("a discharge at step {step} while its use goes on"),
            );
            return Ok(());
        }
        if !self.roster.discharged[pi] {
            self.roster.discharged[pi] = true;
            // One away stays so for the linger (`note`); one there is not.
            if self.roster.present[pi] {
                self.roster.absent_since[pi] = None;
            }
            self.record(Record::Discharged { patient: p, step })?;
        }
        Ok(())
    }

    /// Waits for the reports of step `t` from `expected`.
    async fn collect_reports(
        &mut self,
        t: u32,
        mut expected: BTreeSet<PatientId>,
    ) -> Result<(), AuctioneerError> {
        for (p, report) in std::mem::take(&mut self.early_reports) {
            self.take_report(t, &mut expected, p, report)?;
        }
        let (start, offline) = (Instant::now(), self.offline);
        while !expected.is_empty() {
            let deadline = self.deadline(start, offline, self.config.report_timeout);
            let inbound = match self.next(Some(deadline)).await {
                Wake::Event(inbound) => inbound,
                Wake::Moved => continue,
                Wake::Deadline | Wake::Closed => {
                    for &p in &expected {
                        tracing::warn!("no report of patient {p} for step {t}");
                        self.record(Record::NoReport {
                            patient: p,
                            step: t,
                        })?;
                    }
                    break;
                }
            };
            match inbound {
                Inbound::Report(p, report) => self.take_report(t, &mut expected, p, report)?,
                Inbound::Left(p) => {
                    self.note(&Inbound::Left(p))?;
                    expected.remove(&p);
                }
                Inbound::Failed(e) => return Err(e),
                other => self.note(&other)?,
            }
        }
        Ok(())
    }

    /// One report while step `t`'s reports are collected.
    fn take_report(
        &mut self,
        t: u32,
        expected: &mut BTreeSet<PatientId>,
        p: PatientId,
        report: Report,
    ) -> Result<(), AuctioneerError> {
        let key = self.keys.report(p);
        if report.patient != p || p as usize >= self.n {
            self.drops.reject(&key, "a report of another patient");
        } else if report.step != t {
            return self.late_report(p, report);
        } else if expected.remove(&p) {
            if report.discharged {
                self.discharge(p, t)?;
            }
        } else {
            // Not waited for (it went away before the allocation) or a
            // copy: its discharge still counts.
            return self.late_report(p, report);
        }
        Ok(())
    }

    pub(super) async fn run_steps(&mut self) -> Result<RunSummary, AuctioneerError> {
        let mut steps = self.first_step;
        let mut cut_short = None;
        for t in self.first_step..self.config.ward.run_steps() {
            self.step = t;
            // As the simulator does: stop once nobody takes part any more.
            if !self.wait_for_someone().await? {
                // Cut short: it lost every agent still connected to it (the
                // router never came back, its own link is down). A run whose
                // last patients are discharged (still connected) is done,
                // whoever left it before.
                if !self.departed.is_empty() && self.roster.present() == 0 {
                    cut_short = Some(format!(
                        "no patient left to take part after step {t}: every agent still in the run went away, and patients {:?} stayed away for longer than the grace period ({:?})",
                        self.departed.iter().map(|(p, _)| *p).collect::<Vec<_>>(),
                        self.config.grace
                    ));
                }
                break;
            }
            self.solve_prices(t).await?;
            let outcome = self.run_step(t).await?;
            // Who reports: every patient still active and due once the
            // step is out.
            let stepping = self.stepping(t);
            let grants = outcome.grants;
            self.occupancy.grant(t, grants.iter().copied());
            {
                let mut s = lock(&self.status);
                s.allocations
                    .extend(grants.iter().map(|g| [t, g.patient, g.resource]));
            }
            self.allocations.extend(grants.iter().map(|g| (t, *g)));
            steps = t + 1;
            self.step = steps;
            self.collect_reports(t, stepping).await?;
            if !self.config.pace.is_zero() {
                tokio::time::sleep(self.config.pace).await;
            }
        }
        self.step = steps;
        self.round.store(0, std::sync::atomic::Ordering::Relaxed);
        self.publish_status();
        let complete = cut_short.is_none();
        lock(&self.status).phase = if complete { "finished" } else { "failed" }.to_string();
        let departed: Vec<[u32; 2]> = self.departed.iter().map(|&(p, t)| [p, t]).collect();
        let finish = FinishRecord {
            steps,
            complete,
            reason: cut_short.clone(),
            departed,
            dropped: self.drops.dropped(),
            ignored: self.drops.ignored(),
        };
        lock(&self.open).log.write(&Record::Finish(finish), true)?;
        if let Some(reason) = &cut_short {
            tracing::error!("run {} cut short: {reason}", self.config.ward.run);
        }
        Ok(RunSummary {
            steps,
            allocations: self.allocations.clone(),
            departed: self.departed.clone(),
            dropped: self.drops.dropped(),
            ignored: self.drops.ignored(),
            complete,
            reason: cut_short,
            resumed_at: self.first_step,
        })
    }

    /// After the finish message: waits for every patient's agent to say
    /// its farewell (it heard the finish, and handed its reports to the
    /// collector): one whose token is there, for at most `linger`; one
    /// away, whose token went before the finish or went since without a
    /// farewell (its link died in the last lease before the finish), for
    /// what is left of its grace period. When such a patient registers
    /// again it hears the finish again, and is waited for as one present,
    /// for `linger` from its registration: a patient cut off over the last
    /// steps is not left waiting for an auctioneer that is gone.
    /// Nothing here is logged: the log's finish line is written.
    pub(super) async fn linger(
        &mut self,
        announce: &zenoh::pubsub::Publisher<'_>,
        finish: &Message,
    ) {
        let linger_end = tokio::time::Instant::now() + self.config.linger;
        let mut farewell = vec![false; self.n];
        // When a patient back after the finish registered, plus `linger`.
        let mut back_by: Vec<Option<tokio::time::Instant>> = vec![None; self.n];
        loop {
            let now = tokio::time::Instant::now();
            let mut until: Option<tokio::time::Instant> = None;
            for (p, &said) in farewell.iter().enumerate() {
                if said || !self.roster.joined[p] || self.roster.departed[p].is_some() {
                    continue;
                }
                let due = if self.roster.present[p] {
                    Some(back_by[p].map_or(linger_end, |b| b.max(linger_end)))
                } else {
                    self.roster.absent_since[p]
                        .map(|since| tokio::time::Instant::from_std(since + self.config.grace))
                };
                if let Some(d) = due.filter(|&d| d > now) {
                    until = Some(until.map_or(d, |u| u.max(d)));
                }
            }
            let Some(deadline) = until else {
                break;
            };
            match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Ok(Some(Inbound::Farewell(p))) => {
                    if let Some(f) = farewell.get_mut(p as usize) {
                        *f = true;
                    }
                }
                Ok(Some(Inbound::Left(p))) => {
                    let pi = p as usize;
                    if pi < self.n {
                        let was_present = std::mem::replace(&mut self.roster.present[pi], false);
                        self.roster.token[pi] = false;
                        if was_present && !farewell[pi] && self.roster.absent_since[pi].is_none() {
                            self.roster.absent_since[pi] = Some(Instant::now());
                            tracing::warn!(
                                "patient {p} went away after the finish without its farewell: waiting for it for at most {:?}",
                                self.config.grace
                            );
                        }
                    }
                }
                Ok(Some(Inbound::Joined(p))) => {
                    if let Some(t) = self.roster.token.get_mut(p as usize) {
                        *t = true;
                    }
                }
                Ok(Some(Inbound::Registered(p))) => {
                    let pi = p as usize;
                    if pi < self.n {
                        if self.roster.absent_since[pi].take().is_some() {
                            tracing::info!("patient {p} is back after the run: the finish again");
                        }
                        self.roster.present[pi] = true;
                        back_by[pi] = Some(tokio::time::Instant::now() + self.config.linger);
                        // The run is decided and logged: a failed put
                        // leaves this patient to its grace period, and the
                        // run finished all the same.
                        if let Err(e) = put(announce, finish).await {
                            tracing::warn!("announcing the finish again to patient {p}: {e:#}");
                        }
                    }
                }
                Ok(Some(_)) | Err(_) => {}
                Ok(None) => break,
            }
        }
        let away: Vec<usize> = (0..self.n)
            .filter(|&p| {
                !farewell[p]
                    && self.roster.departed[p].is_none()
                    && !self.roster.present[p]
                    && self.roster.absent_since[p].is_some()
            })
            .collect();
        if !away.is_empty() {
            tracing::warn!(
                "patients {away:?} were away at the finish and did not come back within the grace period ({:?})",
                self.config.grace
            );
        }
    }
}
