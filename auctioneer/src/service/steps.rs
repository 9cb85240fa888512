//! The main task's loop: the join phase, each step's rounds (driven by the
//! bid callback through [`OpenStep`], and here at deadlines and
//! departures), the reports, and the linger after the finish.

use super::open_step::StepOutcome;
use super::{lock, AuctioneerError, Inbound, RunState, RunSummary};
use crate::registry::Registry;
use net::put;
use protocol::wire::{Message, Report};
use protocol::PatientId;
use serde_json::json;
use std::collections::BTreeSet;
use std::sync::atomic::Ordering;
use std::sync::Mutex;
use std::time::Instant;

impl RunState<'_> {
    /// Applies a join or a departure; answers and reports go to the caller.
    pub(super) fn note(
        &mut self,
        inbound: &Inbound,
        registry: Option<&Mutex<Registry>>,
    ) -> Result<(), AuctioneerError> {
        match *inbound {
            Inbound::Joined(p) => {
                let pi = p as usize;
                if pi >= self.n {
                    self.drops
                        .reject(&self.keys.agent_token(p), "a token for an unknown patient");
                } else if registry.is_some_and(|r| !lock(r).is_registered(p)) {
                    self.drops.reject(
                        &self.keys.agent_token(p),
                        "a token of an unregistered patient",
                    );
                } else if !self.roster.joined[pi] && registry.is_some() {
                    self.roster.joined[pi] = true;
                    tracing::info!("patient {p} joined");
                }
            }
            Inbound::Left(p) => {
                let pi = p as usize;
                if pi < self.n && self.roster.joined[pi] && !self.roster.departed[pi] {
                    self.roster.departed[pi] = true;
                    self.departed.push((p, self.step));
                    // Out for good: the open round stops waiting for it, and
                    // the step grants it nothing.
                    let round = {
                        let mut open = lock(&self.open);
                        let round = open.machine.round();
                        open.machine.depart(p);
                        if open.machine.is_complete() {
                            open.advance()?;
                        }
                        round
                    };
                    tracing::warn!("patient {p} left at step {} round {round}", self.step);
                    self.log.line(json!({
                        "event": "left",
                        "patient": p,
                        "step": self.step,
                        "round": round,
                    }))?;
                    self.log.flush()?;
                }
            }
            Inbound::CollectorJoined => self.roster.collector = true,
            Inbound::Report(..) | Inbound::StepDone | Inbound::Failed(_) => {}
        }
        self.publish_status();
        Ok(())
    }

    pub(super) async fn join(&mut self, registry: &Mutex<Registry>) -> Result<(), AuctioneerError> {
        let deadline = tokio::time::Instant::now() + self.config.join_timeout;
        loop {
            let all = self.roster.joined.iter().all(|&j| j);
            if all && (self.roster.collector || !self.config.wait_collector) {
                break;
            }
            match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Err(_) | Ok(None) => {
                    let patients: Vec<PatientId> = (0..self.n)
                        .filter(|&p| !self.roster.joined[p])
                        .map(|p| p as PatientId)
                        .collect();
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
                Ok(Some(inbound)) => match inbound {
                    Inbound::Report(p, _) => self
                        .drops
                        .ignore(&self.keys.report(p), "a report before the run"),
                    other => self.note(&other, Some(registry))?,
                },
            }
        }
        tracing::info!("all {} agents joined run {}", self.n, self.config.ward.run);
        lock(&self.status).phase = "running".to_string();
        Ok(())
    }

    /// Runs step `t`'s rounds for the active patients until its allocation
    /// is published: announces the first round, then waits while the bid
    /// callback drives the rounds. At a round's deadline the patients it
    /// still waits for are taken as resigned for the round (`silent`), and
    /// the main task drives the round on.
    async fn run_step(&mut self, t: u32) -> Result<StepOutcome, AuctioneerError> {
        let announce = {
            let mut open = lock(&self.open);
            let announce = open.machine.start(t, self.roster.active());
            let now = Instant::now();
            open.started = now;
            open.round_opened = now;
            open.first_answer = None;
            open.last_answer = None;
            open.outcome = None;
            open.round.store(0, Ordering::Relaxed);
            announce
        };
        self.publish_status();
        let announce_pub = lock(&self.open).announce_pub.clone();
        put(&announce_pub, &Message::Announce(announce)).await?;
        loop {
            let (deadline, round) = {
                let mut open = lock(&self.open);
                if let Some(outcome) = open.outcome.take() {
                    return Ok(outcome);
                }
                let opened = tokio::time::Instant::from_std(open.round_opened);
                (opened + self.config.round_timeout, open.machine.round())
            };
            let inbound = match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Ok(Some(inbound)) => inbound,
                Ok(None) => {
                    return Err(AuctioneerError::Zenoh(anyhow::anyhow!(
                        "the subscribers closed during step {t}"
                    )))
                }
                Err(_) => {
                    let silent = {
                        let mut open = lock(&self.open);
                        // The callback may have moved on to another round.
                        if !open.machine.is_open() || open.machine.round() != round {
                            continue;
                        }
                        let silent = open.machine.waiting();
                        for &p in &silent {
                            open.machine.give_up(p);
                        }
                        open.advance()?;
                        silent
                    };
                    for p in silent {
                        tracing::warn!(
                            "patient {p} silent past the deadline of step {t} round {round}: resigned for the round"
                        );
                        self.log.line(json!({
                            "event": "silent",
                            "patient": p,
                            "step": t,
                            "round": round,
                        }))?;
                    }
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
                Inbound::Report(p, report) => self.late_report(p, report),
                other => self.note(&other, None)?,
            }
        }
    }

    /// A report that arrived after its step's deadline still counts for
    /// discharge.
    fn late_report(&mut self, p: PatientId, report: Report) {
        let key = self.keys.report(p);
        if report.patient != p || p as usize >= self.n {
            self.drops.reject(&key, "a report of another patient");
            return;
        }
        if report.discharged {
            self.roster.discharged[p as usize] = true;
        }
        self.drops.ignore(&key, "a report after its step");
    }

    /// Waits for the reports of step `t` from `expected`.
    async fn collect_reports(
        &mut self,
        t: u32,
        mut expected: BTreeSet<PatientId>,
    ) -> Result<(), AuctioneerError> {
        for (p, report) in std::mem::take(&mut self.early_reports) {
            self.take_report(t, &mut expected, p, report);
        }
        let deadline = tokio::time::Instant::now() + self.config.report_timeout;
        while !expected.is_empty() {
            let inbound = match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Ok(Some(inbound)) => inbound,
                Err(_) | Ok(None) => {
                    for p in &expected {
                        tracing::warn!("no report of patient {p} for step {t}");
                        self.log
                            .line(json!({"event": "no-report", "patient": p, "step": t}))?;
                    }
                    break;
                }
            };
            match inbound {
                Inbound::Report(p, report) => self.take_report(t, &mut expected, p, report),
                Inbound::Left(p) => {
                    self.note(&Inbound::Left(p), None)?;
                    expected.remove(&p);
                }
                Inbound::Failed(e) => return Err(e),
                other => self.note(&other, None)?,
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
    ) {
        let key = self.keys.report(p);
        if report.patient != p || p as usize >= self.n {
            self.drops.reject(&key, "a report of another patient");
        } else if report.step != t {
            self.drops
                .ignore(&key, format!("a report of step {}", report.step));
        } else if expected.remove(&p) {
            if report.discharged {
                self.roster.discharged[p as usize] = true;
            }
        } else {
            self.drops.ignore(&key, "a duplicate report");
        }
    }

    pub(super) async fn run_steps(&mut self) -> Result<RunSummary, AuctioneerError> {
        let mut allocations = Vec::new();
        let mut steps = 0;
        for t in 0..self.config.ward.horizon {
            // As the simulator does: stop once nobody takes part any more.
            if self.roster.active().is_empty() {
                break;
            }
            self.step = t;
            let outcome = self.run_step(t).await?;
            // Who reports: every patient still active once the step is out.
            let stepping = self.roster.active();
            let grants = outcome.grants;
            let pairs: Vec<[u32; 2]> = grants.iter().map(|g| [g.patient, g.resource]).collect();
            self.log.line(json!({
                "event": "allocation",
                "step": t,
                "rounds": outcome.rounds,
                "grants": pairs,
                "micros": outcome.micros,
                "first_answer_micros": outcome.first_answer_micros,
                "last_answer_micros": outcome.last_answer_micros,
            }))?;
            self.log.flush()?;
            {
                let mut s = lock(&self.status);
                s.allocations
                    .extend(grants.iter().map(|g| [t, g.patient, g.resource]));
            }
            allocations.extend(grants.iter().map(|g| (t, *g)));
            steps = t + 1;
            self.collect_reports(t, stepping).await?;
            if !self.config.pace.is_zero() {
                tokio::time::sleep(self.config.pace).await;
            }
        }
        self.step = steps;
        self.round.store(0, Ordering::Relaxed);
        self.publish_status();
        lock(&self.status).phase = "finished".to_string();
        self.log.line(json!({
            "event": "finish",
            "steps": steps,
            "departed": self.departed,
            "dropped": self.drops.dropped(),
            "ignored": self.drops.ignored(),
        }))?;
        self.log.flush()?;
        Ok(RunSummary {
            steps,
            allocations,
            departed: self.departed.clone(),
            dropped: self.drops.dropped(),
            ignored: self.drops.ignored(),
        })
    }

    /// After the finish message, waits (at most `linger`) for the agents to
    /// leave, so that none misses the message because this process closed.
    pub(super) async fn linger(&mut self) {
        let deadline = tokio::time::Instant::now() + self.config.linger;
        while self.roster.present() > 0 {
            match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Ok(Some(Inbound::Left(p))) => {
                    let pi = p as usize;
                    if pi < self.n {
                        self.roster.departed[pi] = true;
                    }
                }
                Ok(Some(_)) => {}
                Err(_) | Ok(None) => break,
            }
        }
    }
}
