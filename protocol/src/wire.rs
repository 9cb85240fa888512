//! The messages that cross the wire: one struct each, and [`Message`], the
//! one closed enum the codec encodes. See `docs/network.md` for the rounds
//! they make up.
//!
//! What the auctioneer learns of a patient is what an [`Answer`] carries (its
//! bids, or nothing, and for the heuristic baselines its public attributes)
//! and the step bookkeeping of a [`Report`]. Nothing here can carry a
//! patient's model.

use crate::market::{MarketStep, MarketTotals};
use crate::prices::Prices;
use crate::{Bid, BidKind, Grant, Health, PatientId, PublicAttributes, ResourceId};
use serde::{Deserialize, Serialize};

/// The version every encoded message starts with. A process drops a message
/// of any other version. Bump it whenever a message below changes shape.
pub const PROTOCOL_VERSION: u16 = 7;

/// What the auctioneer asks of the agents in a round.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Ask {
    /// One round, every bid the agent has (`regret-single`).
    Single(BidKind),
    /// An iterative round: the agent's best bid on a resource that is still
    /// free (`regret-iterative`, `value-iterative`).
    Iterative(BidKind),
    /// One round: the agent declares its eligible resource (as a bid of
    /// amount 0) and sends its [`PublicAttributes`] (`fcfs`,
    /// `sickest-first`). Those baselines trade the patient's privacy for it.
    Attributes,
}

/// The start of a round: `aucmdp/<run>/announce`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Announce {
    pub step: u32,
    /// 0 for the first round of a step.
    pub round: u32,
    pub ask: Ask,
    /// The resources nobody has won yet in this step, in id order.
    pub free: Vec<ResourceId>,
    /// What earlier rounds of this step granted: a patient listed here does
    /// not answer.
    pub granted: Vec<Grant>,
}

/// An agent's move in a round: `aucmdp/<run>/bid/<patient>`. No bids is a
/// resignation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Answer {
    pub step: u32,
    pub round: u32,
    /// Must equal the patient of the key it is published on, and of every bid.
    pub patient: PatientId,
    /// At most one in an iterative round; every bid in a single round.
    pub bids: Vec<Bid>,
    /// True when the agent holds other bids, on free resources, that it may
    /// make in a later round. An iterative round's loser with `more = false`
    /// has nothing left to bid, so the auctioneer does not wait for it again.
    pub more: bool,
    /// Sent only when the round asked [`Ask::Attributes`].
    pub attributes: Option<PublicAttributes>,
}

/// A step's allocation: `aucmdp/<run>/alloc`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Allocation {
    pub step: u32,
    /// Sorted by patient.
    pub grants: Vec<Grant>,
}

/// A step's public market statistics (`protocol::market`):
/// `aucmdp/<run>/market`, published by the auctioneer after the step is
/// logged and before its allocation. No patient identity is in it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Market {
    pub step: u32,
    pub resources: MarketStep,
    /// Steps `0..=step`, summed: `totals.steps == step + 1`.
    pub totals: MarketTotals,
}

/// A round of a solve of the prices (`beliefs = "priced"`,
/// `protocol::prices`): `aucmdp/<run>/prices`, public. Before the bids of
/// a step `step` where the ward's settings re-solve, the auctioneer
/// publishes rounds `0..rounds`, each answered by every patient's
/// [`Demand`], and then the solve's result with `last`: the prices every
/// patient plans with until the next solve. No patient identity is in it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PriceRound {
    /// The step being solved: the window starts there (`prices.from`).
    pub step: u32,
    /// The round (the result carries the number of rounds made).
    pub round: u32,
    pub prices: Prices,
    /// The solve's result: not a round to answer, the prices to plan with.
    pub last: bool,
}

/// A patient's answer to a [`PriceRound`]: `aucmdp/<run>/demand/<patient>`,
/// which only its agent writes and only the auctioneer reads. It carries
/// the patient's expected use of each resource at each step of the
/// window under the round's prices, and nothing else.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Demand {
    pub step: u32,
    pub round: u32,
    /// Must equal the patient of the key it is published on.
    pub patient: PatientId,
    /// `uses[(t - step) * m + r]`, as the round's prices are laid out.
    pub uses: Vec<f64>,
}

/// The end of the run: `aucmdp/<run>/announce`. Agents exit on it, each
/// once the statistics collector, where the run has one, holds its
/// reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Finish {
    /// The number of steps the run made.
    pub steps: u32,
    /// The run has a statistics collector: before leaving, an agent hands
    /// it its reports ([`Handover`]) until it confirms holding them all.
    pub collector: bool,
}

/// An agent that heard the finish (and, where the run has a collector,
/// handed its reports over) says it is leaving: the payload of a query on
/// its own `aucmdp/<run>/register/<patient>`, which the auctioneer answers
/// with the same message. The auctioneer, lingering after the finish,
/// waits for a patient whose token goes without it: its link died, and it
/// has yet to hear the finish.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Farewell {
    pub patient: PatientId,
    /// The steps of the finish it heard.
    pub steps: u32,
}

/// The most reports one [`Handover`] carries, so that a handover of the
/// longest horizon stays under the codec's message limit (a report is at
/// most 20 bytes encoded: a full handover is under 21 KB of the 64 KiB).
pub const HANDOVER_REPORTS: usize = 1_000;

/// An agent's reports for the statistics collector, at the run's end: the
/// payload of a query on `aucmdp/<run>/handover/<patient>`. Reports go out
/// as the steps happen, on the report key; one published while a link was
/// down reaches nobody, and this query, answered or asked again, is the
/// one delivery that is confirmed. An empty `reports` asks only how many
/// the collector holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Handover {
    pub patient: PatientId,
    /// At most [`HANDOVER_REPORTS`], each of `patient`.
    pub reports: Vec<Report>,
}

/// The collector's answer to a [`Handover`]: how many of the patient's
/// reports it now holds, after taking those handed over.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Collected {
    pub patient: PatientId,
    pub held: u32,
}

/// What a step did to a patient, for the experiment's statistics:
/// `aucmdp/<run>/report/<patient>`. The auctioneer reads only `step` and
/// `discharged` (a discharged patient takes part in nothing).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub patient: PatientId,
    pub step: u32,
    pub reward: f64,
    pub health: Health,
    pub discharged: bool,
}

/// The run an agent believes it joins: its ward's size and digest (see
/// `protocol::ward`). The auctioneer refuses an agent whose belief differs
/// from its own, naming the field. Nothing here is private: no seed, no
/// model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunCheck {
    /// The ward's SHA-256 digest.
    pub ward: [u8; 32],
    pub patients: u32,
    pub resources: u32,
    pub pathway_length: u32,
    pub horizon: u32,
}

impl RunCheck {
    /// The first field where `self` and `other` differ, with both values.
    pub fn mismatch(&self, other: &RunCheck) -> Option<(&'static str, String, String)> {
        let hex = |d: &[u8; 32]| {
            let s: String = d.iter().map(|b| format!("{b:02x}")).collect();
            format!("sha256:{s}")
        };
        let fields = [
            ("patients", self.patients, other.patients),
            ("resources", self.resources, other.resources),
            ("pathway_length", self.pathway_length, other.pathway_length),
            ("horizon", self.horizon, other.horizon),
        ];
        if let Some((f, a, b)) = fields.into_iter().find(|(_, a, b)| a != b) {
            return Some((f, a.to_string(), b.to_string()));
        }
        (self.ward != other.ward).then(|| ("ward digest", hex(&self.ward), hex(&other.ward)))
    }
}

/// A registration query's payload: `aucmdp/<run>/register/<patient>`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Register {
    /// The patient index on the agent's card; it must equal the key's.
    pub claim: PatientId,
    /// Chosen at random by the agent process. A repeated query with the
    /// same nonce gets the same answer, so a lost reply can be asked again.
    pub nonce: u64,
    pub run: RunCheck,
}

/// The auctioneer's reply to a [`Register`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Registration {
    /// Admitted, with what the run has logged so far, so that an agent that
    /// joins late (a restart, a rejoin after a lost link, a restarted
    /// auctioneer) can bring its state up to the run's.
    Accepted {
        patient: PatientId,
        history: History,
    },
    Refused {
        reason: String,
        /// The refusal may not last: the index is held by an agent whose
        /// token the auctioneer still sees (a killed process's token goes
        /// within milliseconds, a cut-off one's at the link lease), so the
        /// agent may keep asking.
        retry: bool,
    },
}

/// What the auctioneer's log holds of one patient: how many steps are
/// logged (and so published or about to be: a step is logged before it is
/// published), and in which of them the patient was granted a resource,
/// as a bitmap (bit `t % 8` of byte `t / 8`), so that a ward of 100,000
/// steps fits in 12.5 kB. An agent replays its card's dynamics over these
/// steps to recover its state: its health stream is a function of its card
/// and the step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct History {
    /// Steps `0..logged` are in the log.
    pub logged: u32,
    pub granted: Vec<u8>,
    /// The resource of each granted step, in step order (one per bit set
    /// in `granted`): on a pathway with several eligible resources the
    /// step alone does not say which one the patient received.
    pub resources: Vec<ResourceId>,
    /// The market totals of steps `0..logged` (public: every patient
    /// could have heard them), for a patient whose beliefs learn from
    /// them.
    pub market: MarketTotals,
    /// `beliefs = "priced"`: the prices of the last solve logged (public:
    /// every patient heard them), so that a patient that rejoins bids from
    /// the same prices as it would have. Boxed: a message stays small
    /// where no prices are solved.
    pub prices: Option<Box<Prices>>,
}

impl History {
    /// A history of `logged` steps with the grants `(step, resource)`, in
    /// step order (at most one per step; a later one of the same step, or
    /// one out of order or past `logged`, is left out).
    pub fn new(logged: u32, grants: impl IntoIterator<Item = (u32, ResourceId)>) -> History {
        let mut granted = vec![0u8; (logged as usize).div_ceil(8)];
        let mut resources = Vec::new();
        let mut last = None;
        for (t, r) in grants {
            if t < logged && last.is_none_or(|l| t > l) {
                granted[(t / 8) as usize] |= 1 << (t % 8);
                resources.push(r);
                last = Some(t);
            }
        }
        History {
            logged,
            granted,
            resources,
            market: MarketTotals::default(),
            prices: None,
        }
    }

    /// The same history with the market totals of its steps.
    pub fn with_market(self, market: MarketTotals) -> History {
        History { market, ..self }
    }

    /// The same history with the last solve's prices.
    pub fn with_prices(self, prices: Option<Prices>) -> History {
        History {
            prices: prices.map(Box::new),
            ..self
        }
    }

    /// Whether the patient was granted a resource in step `t`.
    pub fn granted(&self, t: u32) -> bool {
        t < self.logged
            && self
                .granted
                .get((t / 8) as usize)
                .is_some_and(|b| b & (1 << (t % 8)) != 0)
    }

    /// The resource the patient was granted in step `t`, if any.
    pub fn grant(&self, t: u32) -> Option<ResourceId> {
        if !self.granted(t) {
            return None;
        }
        let whole: u32 = self.granted[..(t / 8) as usize]
            .iter()
            .map(|b| b.count_ones())
            .sum();
        let part = (self.granted[(t / 8) as usize] & ((1u8 << (t % 8)) - 1)).count_ones();
        self.resources.get((whole + part) as usize).copied()
    }

    /// The bitmap is exactly as long as `logged` needs, with one resource
    /// per step it sets, and the market totals are of those steps (or
    /// absent: no step, or none kept).
    pub fn is_well_formed(&self) -> bool {
        self.granted.len() == (self.logged as usize).div_ceil(8)
            && self
                .granted
                .last()
                .is_none_or(|b| self.logged.is_multiple_of(8) || b >> (self.logged % 8) == 0)
            && self.resources.len()
                == self
                    .granted
                    .iter()
                    .map(|b| b.count_ones() as usize)
                    .sum::<usize>()
            && (self.market.steps == self.logged || self.market == MarketTotals::default())
            && self.market.bids.len() == self.market.grants.len()
            && self
                .prices
                .as_ref()
                .is_none_or(|p| p.is_valid() && p.from <= self.logged)
    }
}

/// Every message of the protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Message {
    Announce(Announce),
    Answer(Answer),
    Allocation(Allocation),
    Finish(Finish),
    Report(Report),
    Register(Register),
    Registration(Registration),
    Market(Market),
    Handover(Handover),
    Collected(Collected),
    Farewell(Farewell),
    Prices(PriceRound),
    Demand(Demand),
}

impl Message {
    /// The variant's name, for logs.
    pub fn name(&self) -> &'static str {
        match self {
            Message::Announce(_) => "announce",
            Message::Answer(_) => "answer",
            Message::Allocation(_) => "allocation",
            Message::Finish(_) => "finish",
            Message::Report(_) => "report",
            Message::Register(_) => "register",
            Message::Registration(_) => "registration",
            Message::Market(_) => "market",
            Message::Handover(_) => "handover",
            Message::Collected(_) => "collected",
            Message::Farewell(_) => "farewell",
            Message::Prices(_) => "prices",
            Message::Demand(_) => "demand",
        }
    }

    /// Checks what the types cannot: every number finite, every bid on the
    /// sender's own patient. The codec calls it on every decoded message.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |what: &str, x: f64| {
            if x.is_finite() {
                Ok(())
            } else {
                Err(format!("{what} is {x}, not a finite number"))
            }
        };
        match self {
            Message::Answer(a) => {
                for bid in &a.bids {
                    if bid.patient != a.patient {
                        return Err(format!(
                            "answer of patient {} holds a bid of patient {}",
                            a.patient, bid.patient
                        ));
                    }
                    finite("bid amount", bid.amount)?;
                }
                if let Some(attr) = &a.attributes {
                    finite("criticality", attr.criticality)?;
                }
                Ok(())
            }
            Message::Report(r) => finite("reward", r.reward),
            Message::Handover(h) => {
                if h.reports.len() > HANDOVER_REPORTS {
                    return Err(format!(
                        "a handover of {} reports, more than {HANDOVER_REPORTS}",
                        h.reports.len()
                    ));
                }
                for r in &h.reports {
                    if r.patient != h.patient {
                        return Err(format!(
                            "a handover of patient {} holds a report of patient {}",
                            h.patient, r.patient
                        ));
                    }
                    finite("reward", r.reward)?;
                }
                Ok(())
            }
            Message::Market(m) => {
                let n = m.resources.resources.len() as u32;
                m.totals.check(n)?;
                if m.totals.steps != m.step.saturating_add(1) {
                    return Err(format!(
                        "market statistics of step {} with totals of {} steps",
                        m.step, m.totals.steps
                    ));
                }
                Ok(())
            }
            Message::Prices(p) => {
                if !p.prices.is_valid() {
                    return Err(format!(
                        "prices of step {} of {} values over {} resources: each must be a finite number, not negative, in whole steps, at most {}",
                        p.step,
                        p.prices.prices.len(),
                        p.prices.m,
                        crate::prices::MAX_PRICE_CELLS
                    ));
                }
                if p.prices.from != p.step {
                    return Err(format!(
                        "prices of step {} over a window from step {}",
                        p.step, p.prices.from
                    ));
                }
                Ok(())
            }
            // Shape and range against the round: `prices::validate_demand`,
            // by the auctioneer, which knows the round.
            Message::Demand(d) => match d.uses.iter().position(|u| !u.is_finite()) {
                Some(i) => Err(format!(
                    "demand of patient {} entry {i} is {}, not a finite number",
                    d.patient, d.uses[i]
                )),
                None => Ok(()),
            },
            Message::Registration(Registration::Accepted { history, .. })
                if !history.is_well_formed() =>
            {
                Err(format!(
                    "a history of {} steps with a bitmap of {} bytes and {} granted resources",
                    history.logged,
                    history.granted.len(),
                    history.resources.len()
                ))
            }
            _ => Ok(()),
        }
    }
}

/// The document the auctioneer's `aucmdp/<run>/status` queryable answers,
/// as JSON, so that any zenoh client (with the observer's credentials) can
/// read it without this crate.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub run: String,
    pub mechanism: String,
    /// `joining`, `running`, `finished`, or `failed` (cut short: see the
    /// log's finish record).
    pub phase: String,
    /// The step under way (or the number of steps made, once finished).
    pub step: u32,
    pub round: u32,
    /// Patients taking part: joined, not gone, not discharged.
    pub active: Vec<PatientId>,
    /// Patients away for longer than the grace period: out for good.
    pub departed: Vec<PatientId>,
    /// Every grant so far, as `[step, patient, resource]`.
    pub allocations: Vec<[u32; 3]>,
    /// Messages dropped as malformed, oversized, of the wrong version or
    /// kind, or invalid.
    pub dropped: u64,
    /// Well-formed messages ignored: duplicates, late or unexpected.
    pub ignored: u64,
}
