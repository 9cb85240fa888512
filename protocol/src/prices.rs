//! Prices on the resources, found by tâtonnement (`beliefs = "priced"`,
//! docs/model.md "Priced beliefs"): the auctioneer publishes a price for
//! every resource at every step of a window, each patient answers only its
//! expected use of each resource at each step under those prices, and the
//! auctioneer moves every price by its excess demand. After a bounded
//! number of rounds the prices are fixed until the next re-solve, and every
//! patient plans with them.
//!
//! The rule is here, once: the in-process simulator and the networked
//! auctioneer both drive a [`Tatonnement`], and both check a patient's
//! answer with [`validate_demand`], so the prices the run plans with are
//! the same to the bit in process and over the wire.
//!
//! # The rule
//!
//! Prices `lambda[t][r] >= 0` over the window's steps `t = from..to`.
//! Round `k = 0, 1, ...` publishes `lambda_k` (`lambda_0` is zero at the
//! first solve and the last solve's prices at a re-solve), sums the
//! patients' expected uses `u_k[t][r]` in patient order, and moves
//!
//! `lambda_{k+1} = max(0, lambda_k + step / sqrt(k + 1) * (u_k - copies))`.
//!
//! This is the projected subgradient step on the Lagrangian dual
//! (docs/model.md §6.5) with a diminishing step: the auctioneer knows no
//! patient's value, so Polyak's step, which the bound uses, is not
//! available to it. The prices the patients then plan with are the mean
//! of `lambda_1..lambda_K` (the ergodic mean), which moves less from one
//! round to the next than the last iterate does where a patient's use
//! jumps between zero and one.

use serde::{Deserialize, Serialize};

/// What a priced patient plans with beside the prices.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Plan {
    /// The Lagrangian bound's problem (docs/model.md §6.5): every resource
    /// it asks for is obtained, at its price.
    #[default]
    Relaxed,
    /// The paper's MDP (docs/model.md §4.2), a bid winning with the
    /// patient's own obtention belief, and a won resource paid at its
    /// price: at zero prices the paper's policy.
    Belief,
}

impl Plan {
    pub fn name(self) -> &'static str {
        match self {
            Plan::Relaxed => "relaxed",
            Plan::Belief => "belief",
        }
    }
}

/// How the prices are found and how often (a ward's public fact).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriceSettings {
    /// Steps between re-solves: the prices are found before step 0 and
    /// again, from the patients' current states, at every multiple of
    /// `every`. Zero: before step 0 only.
    pub every: u32,
    /// Tâtonnement rounds per solve.
    pub rounds: u32,
    /// The step of the first round, in reward per unit of excess use.
    pub step: f64,
    /// What the patients plan with beside the prices.
    pub plan: Plan,
}

impl Default for PriceSettings {
    fn default() -> PriceSettings {
        PriceSettings {
            every: 1,
            rounds: 40,
            step: 1.0,
            plan: Plan::Relaxed,
        }
    }
}

/// A ward holds these settings only once `invalid` found nothing: `step`
/// is finite, so equality is an equivalence.
impl Eq for PriceSettings {}

/// The most rounds a solve may take: a bound on what a ward can ask of
/// every patient per re-solve.
pub const MAX_ROUNDS: u32 = 10_000;

impl PriceSettings {
    /// Whether the prices are solved again at step `t` (always at 0).
    pub fn resolves_at(&self, t: u32) -> bool {
        t == 0 || (self.every > 0 && t.is_multiple_of(self.every))
    }

    /// A field of these settings that is out of range, with its value.
    pub fn invalid(&self) -> Option<String> {
        if self.rounds == 0 || self.rounds > MAX_ROUNDS {
            return Some(format!(
                "rounds = {}: must be 1 to {MAX_ROUNDS}",
                self.rounds
            ));
        }
        if !(self.step.is_finite() && self.step > 0.0) {
            return Some(format!("step = {}: must be a positive number", self.step));
        }
        None
    }
}

/// The most prices one round may publish (steps x resources): one
/// [`crate::wire::PriceRound`] of them, 8 bytes each, stays under the
/// codec's message limit.
pub const MAX_PRICE_CELLS: usize = 7_000;

/// Prices over a window of steps: `prices[(t - from) * m + r]` for steps
/// `t` in `from..from + steps`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Prices {
    pub from: u32,
    pub m: u32,
    pub prices: Vec<f64>,
}

impl Prices {
    /// Zero prices over `steps` steps from `from`.
    pub fn zero(from: u32, steps: u32, m: u32) -> Prices {
        Prices {
            from,
            m,
            prices: vec![0.0; steps as usize * m as usize],
        }
    }

    /// The steps the window covers.
    pub fn steps(&self) -> u32 {
        if self.m == 0 {
            0
        } else {
            (self.prices.len() / self.m as usize) as u32
        }
    }

    /// The price of `r` at step `t`; zero outside the window (no capacity
    /// binds where nothing is priced).
    pub fn at(&self, t: u32, r: usize) -> f64 {
        if t < self.from || r >= self.m as usize {
            return 0.0;
        }
        let i = (t - self.from) as usize * self.m as usize + r;
        self.prices.get(i).copied().unwrap_or(0.0)
    }

    /// Whether every price is finite and not negative, and the shape is
    /// whole.
    pub fn is_valid(&self) -> bool {
        self.m > 0
            && self.prices.len() <= MAX_PRICE_CELLS
            && self.prices.len().is_multiple_of(self.m as usize)
            && self.prices.iter().all(|p| p.is_finite() && *p >= 0.0)
    }
}

/// Why a patient's demand was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DemandError {
    #[error("the demand has {got} entries, not {want} (steps x resources)")]
    Shape { got: usize, want: usize },
    #[error(
        "entry {index} is {value}: a use must be a number in [0, 1] (to within {DEMAND_SLACK})"
    )]
    Range { index: usize, value: String },
}

/// How far past 1 an honest use may be: a use is a sum of probabilities
/// that add to at most 1, and the sum may round a few units of the last
/// place past it. The answer is taken as it is, unclamped, so that the
/// prices stay the simulator's to the bit.
pub const DEMAND_SLACK: f64 = 1e-9;

/// A patient's expected uses, checked against the window: one entry per
/// step and resource, each a finite number in `[0, 1]` (a patient holds
/// at most one copy of anything at a step), to within [`DEMAND_SLACK`]
/// of rounding above.
pub fn validate_demand(prices: &Prices, demand: &[f64]) -> Result<(), DemandError> {
    if demand.len() != prices.prices.len() {
        return Err(DemandError::Shape {
            got: demand.len(),
            want: prices.prices.len(),
        });
    }
    match demand
        .iter()
        .position(|u| !(u.is_finite() && (0.0..=1.0 + DEMAND_SLACK).contains(u)))
    {
        Some(index) => Err(DemandError::Range {
            index,
            value: demand[index].to_string(),
        }),
        None => Ok(()),
    }
}

/// One solve of the prices: the rounds' prices in, the patients' demand
/// summed in patient order, the next round's prices out.
#[derive(Clone, Debug)]
pub struct Tatonnement {
    settings: PriceSettings,
    copies: Vec<f64>,
    current: Prices,
    /// The sum of `lambda_1..lambda_k`.
    sum: Vec<f64>,
    round: u32,
    total: Vec<f64>,
}

impl Tatonnement {
    /// A solve over steps `from..from + steps` with `copies[r]` copies of
    /// each resource at every step.
    pub fn new(settings: PriceSettings, from: u32, steps: u32, copies: &[u32]) -> Tatonnement {
        let m = copies.len() as u32;
        let current = Prices::zero(from, steps, m);
        let cells = current.prices.len();
        Tatonnement {
            settings,
            copies: copies.iter().map(|&c| f64::from(c)).collect(),
            current,
            sum: vec![0.0; cells],
            round: 0,
            total: vec![0.0; cells],
        }
    }

    /// The same solve starting from `previous`'s prices where its window
    /// overlaps this one (a re-solve starts from the last solve's prices:
    /// the market moves little in a few steps, so the rounds start near
    /// where they end).
    pub fn starting_from(mut self, previous: &Prices) -> Tatonnement {
        let m = self.copies.len();
        if previous.m as usize != m {
            return self;
        }
        let from = self.current.from;
        for (i, p) in self.current.prices.iter_mut().enumerate() {
            let t = from + (i / m) as u32;
            *p = previous.at(t, i % m);
        }
        self
    }

    /// The round under way (0 first).
    pub fn round(&self) -> u32 {
        self.round
    }

    /// Whether every round is done.
    pub fn done(&self) -> bool {
        self.round >= self.settings.rounds
    }

    /// The prices the round under way publishes.
    pub fn prices(&self) -> &Prices {
        &self.current
    }

    /// Adds one patient's demand to the round's total. The caller adds
    /// them in patient order (the sum is taken in that order, so the
    /// prices do not depend on which answer arrived first) and only
    /// demands [`validate_demand`] accepted.
    pub fn add(&mut self, demand: &[f64]) {
        for (t, u) in self.total.iter_mut().zip(demand) {
            *t += u;
        }
    }

    /// Ends the round: moves the prices by the excess demand and starts
    /// the next round, whose total starts at zero.
    pub fn end_round(&mut self) {
        let m = self.copies.len();
        let step = self.settings.step / f64::from(self.round + 1).sqrt();
        for (i, (p, u)) in self.current.prices.iter_mut().zip(&self.total).enumerate() {
            let excess = u - self.copies[i % m];
            *p = (*p + step * excess).max(0.0);
        }
        for (s, p) in self.sum.iter_mut().zip(&self.current.prices) {
            *s += p;
        }
        self.total.iter_mut().for_each(|t| *t = 0.0);
        self.round += 1;
    }

    /// The prices the patients plan with: the mean of the rounds' moved
    /// prices (zero before any round ended).
    pub fn result(&self) -> Prices {
        let rounds = f64::from(self.round.max(1));
        Prices {
            from: self.current.from,
            m: self.current.m,
            prices: self.sum.iter().map(|s| s / rounds).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn excess_demand_raises_a_price_and_spare_capacity_keeps_it_at_zero() {
        let settings = PriceSettings {
            every: 0,
            rounds: 3,
            step: 1.0,
            plan: Plan::Relaxed,
        };
        let mut t = Tatonnement::new(settings, 2, 1, &[1, 1]);
        while !t.done() {
            // Two patients want resource 0; nobody wants resource 1.
            t.add(&[1.0, 0.0]);
            t.add(&[1.0, 0.0]);
            t.end_round();
        }
        let p = t.result();
        assert_eq!(p.from, 2);
        assert!(p.at(2, 0) > 0.0);
        assert_eq!(p.at(2, 1), 0.0);
        assert_eq!(p.at(1, 0), 0.0, "before the window");
        assert_eq!(p.at(3, 0), 0.0, "after the window");
        // A re-solve a step later starts where this one ended.
        let again = Tatonnement::new(settings, 2, 2, &[1, 1]).starting_from(&t.prices().clone());
        assert_eq!(again.prices().at(2, 0), t.prices().at(2, 0));
        assert_eq!(again.prices().at(3, 0), 0.0);
    }

    #[test]
    fn a_demand_of_the_wrong_shape_or_range_is_refused() {
        let prices = Prices::zero(0, 2, 2);
        let check = |d: &[f64], ok: bool| {
            assert_eq!(validate_demand(&prices, d).is_ok(), ok, "{d:?}");
        };
        check(&[0.0, 1.0, 0.5, 0.25], true);
        // A sum of probabilities rounded a unit of the last place past 1.
        check(&[0.0, 1.0000000000000002, 0.5, 0.25], true);
        check(&[0.0, 1.000001, 0.5, 0.25], false);
        check(&[0.0, 1.0, 0.5], false);
        check(&[0.0, 1.5, 0.5, 0.25], false);
        check(&[0.0, -0.1, 0.5, 0.25], false);
        check(&[0.0, f64::NAN, 0.5, 0.25], false);
        check(&[0.0, f64::INFINITY, 0.5, 0.25], false);
    }

    #[test]
    fn settings_out_of_range_are_named() {
        let bad = |s: PriceSettings, field: &str| {
            let e = s.invalid().expect("invalid");
            assert!(e.starts_with(field), "{e}");
        };
        let d = PriceSettings::default();
        assert!(d.invalid().is_none());
        bad(PriceSettings { rounds: 0, ..d }, "rounds");
        bad(PriceSettings { step: 0.0, ..d }, "step");
        bad(
            PriceSettings {
                step: f64::NAN,
                ..d
            },
            "step",
        );
    }
}
