//! Backward induction over a patient's `(t, h, had, have)` states
//! (docs/model.md §4.2), and the regret and value bids read off the solution.

use crate::belief::ObtentionTable;
use crate::model::{
    is_discharge, positions, Category, PatientModel, ResourceState, Shape, Space, Twins, REWARD,
};
use protocol::{BidKind, Health, ResourceId};

/// A patient's solved MDP: `V_t` for every `(t, h, resource state)`, from
/// which the regret and `Q` of every eligible resource are read when a bid
/// is asked for.
///
/// `V` is flat, indexed `((tau - t) * 3 + h) * S + s` with `S` resource
/// states in the pathway's [`Space`] order (on the paper's pathway,
/// docs/model.md §2.2, `S = 2K + 1`
/// in [`ResourceState::index`] order). The steps run backwards so that the
/// backward induction writes the table from the first byte to the last:
/// fresh memory is faulted in one page after the other, which is markedly
/// cheaper than backwards.
///
/// The regret and `Q` of `(t, h, s)` and an eligible resource are not
/// stored (over every step and pair they were ten times `V`'s size on a
/// partial order, and writing them most of a solve's time): they are a
/// function of `V_{t+1}` alone, and [`Policy::bids`] computes them from it
/// by the same floating-point operations, in the same order, as the
/// backward induction did, so they are its numbers to the bit. What that
/// reads beside `V` is kept from the solve: per state its category and its
/// successor without a grant, per eligible pair its successor with the
/// grant (`eligible` and `offsets` list every state's eligible positions,
/// their successors `granted[offsets[s]..offsets[s + 1]]`).
///
/// On a pathway with twin positions ([`Twins`]) the states solved are one
/// per class of states that differ by a permutation of twins, whose
/// numbers are equal to the bit; a state is answered for through its
/// class's canonical state, its resources by its own positions.
#[derive(Clone, Debug)]
pub struct Policy {
    k: u32,
    horizon: u32,
    /// The states solved: every state, or one per class of twins.
    space: Space,
    twins: Twins,
    /// The resource of each pathway position.
    resources: Vec<ResourceId>,
    /// Per state, its eligible positions (a bit set).
    eligible: Vec<u64>,
    /// Per state, where its eligible pairs start in `granted`.
    offsets: Vec<u32>,
    /// Per eligible pair, the index of `adv(s, j)`.
    granted: Vec<u32>,
    /// Per state, the index of `adv(s, none)`.
    not_granted: Vec<u32>,
    /// Per state, the index of its category's rows in `rows`.
    category: Vec<u8>,
    /// `P(. | h, category)`, per category and `h`.
    rows: [[[f64; 3]; 3]; 4],
    /// The index of the discharge state's resources.
    discharge: usize,
    /// `V_t` for `t = 0..=tau`; `V_tau = 0`.
    value: Vec<f64>,
}

/// The belief that a bid on a resource with `copies` copies wins, from the
/// patient's belief `p` for one: `1 - (1 - p)^copies`, exactly `p` for one
/// copy (docs/model.md "The patient's MDP").
pub fn with_copies(p: f64, copies: u32) -> f64 {
    if copies <= 1 {
        p
    } else {
        1.0 - (1.0 - p).powi(copies.min(i32::MAX as u32) as i32)
    }
}

/// What the backward induction reads of a pathway's [`Space`], looked up
/// once per solve: per state its category and its successor without a
/// grant, per eligible pair (state, position) its successor with the grant,
/// its resource, its copies and (for a belief fixed over time) its belief.
struct Tables {
    /// Per state, its eligible positions.
    eligible: Vec<u64>,
    /// Per state, where its eligible pairs start; `n_states + 1` entries.
    offsets: Vec<u32>,
    /// Per state, the index of its category's rows in `rows`.
    category: Vec<u8>,
    /// Per state, the index of `adv(s, none)`.
    not_granted: Vec<u32>,
    /// Per eligible pair, the index of `adv(s, j)`.
    granted: Vec<u32>,
    options: Vec<ResourceId>,
    copies: Vec<u32>,
    /// Per eligible pair and health, [`with_copies`] of the state's belief
    /// `beliefs.p`.
    p: Vec<[f64; 3]>,
    /// `P(. | h, category)`, per category and `h`.
    rows: [[[f64; 3]; 3]; 4],
    /// The index of the discharge state's resources (every position `Had`).
    discharge: usize,
}

impl Tables {
    /// The tables over `space`'s states (canonical under `twins`), with
    /// each state's belief for one copy from `belief(i, s)`.
    fn of(
        model: &PatientModel,
        space: &Space,
        twins: &Twins,
        belief: impl Fn(usize, ResourceState) -> [f64; 3],
    ) -> Tables {
        let k = model.k();
        let shape = model.shape();
        let n_states = space.len();
        let index = |s: ResourceState| {
            space
                .index(twins.canonical(s))
                .expect("the space is closed") as u32
        };
        let mut tables = Tables {
            eligible: Vec::with_capacity(n_states),
            offsets: Vec::with_capacity(n_states + 1),
            category: Vec::with_capacity(n_states),
            not_granted: Vec::with_capacity(n_states),
            granted: Vec::new(),
            options: Vec::new(),
            copies: Vec::new(),
            p: Vec::new(),
            rows: Category::ALL.map(|c| Health::ALL.map(|h| model.health.row(h, c))),
            discharge: index(ResourceState {
                had: shape.all(),
                have: None,
            }) as usize,
        };
        for (i, &s) in space.states().iter().enumerate() {
            let eligible = s.eligible(shape);
            tables.eligible.push(eligible);
            tables.offsets.push(tables.options.len() as u32);
            tables.category.push(s.category(k).index() as u8);
            tables.not_granted.push(index(s.advance_in(shape, None)));
            let p = if eligible == 0 {
                [0.0; 3]
            } else {
                belief(i, s)
            };
            for j in positions(eligible) {
                let copies = model.copies(j);
                tables.granted.push(index(s.advance_in(shape, Some(j))));
                tables.options.push(model.pathway[j as usize]);
                tables.copies.push(copies);
                tables.p.push(p.map(|p| with_copies(p, copies)));
            }
        }
        tables.offsets.push(tables.options.len() as u32);
        tables
    }
}

/// A regret's place in the iterative auction's order: its bits when it is
/// positive (for positive numbers the order of the bits is
/// [`f64::total_cmp`]'s), 0 when it is not, and no bid is made.
fn rank_key(regret: f64) -> u64 {
    if regret > 0.0 {
        regret.to_bits()
    } else {
        0
    }
}

/// Sorts a state's pairs (local indices into `keys`, which holds each one's
/// [`rank_key`] and resource) into the iterative auction's order: the
/// largest positive regret first, equal ones by smaller resource id, then
/// by position, which is the order the standard library's stable sort
/// gives the pairs listed by position. The pairs without a bid come last.
/// The order is strict, so any sort gives it; an insertion sort is quick on
/// the few pairs of a state, in the order of the step before.
fn sort_ranked(order: &mut [u8], keys: &[(u64, ResourceId)]) {
    let before = |a: u8, b: u8| {
        let (x, y) = (keys[a as usize], keys[b as usize]);
        x.0 > y.0 || (x.0 == y.0 && (x.1 < y.1 || (x.1 == y.1 && a < b)))
    };
    for i in 1..order.len() {
        let item = order[i];
        let mut j = i;
        while j > 0 && before(item, order[j - 1]) {
            order[j] = order[j - 1];
            j -= 1;
        }
        order[j] = item;
    }
}

impl Policy {
    /// The bytes of a solved policy's table for the paper's pathways
    /// (docs/model.md §2.2) of length
    /// `k` over `horizon` steps: `V` for `horizon + 1` steps over `3 (2k +
    /// 1)` states, each an `f64` (the regret and `Q` are not stored). What
    /// a run's memory is made of (`scenario::sim::budget`); the per-state and
    /// per-pair lookups beside it do not grow with the horizon and are
    /// small.
    pub fn bytes(k: u32, horizon: u32) -> u64 {
        let states = ResourceState::count(k) as u64;
        8 * 3 * states * (u64::from(horizon) + 1)
    }

    /// The bytes of a solved policy's table on any pathway, from its
    /// shape and twins: `V` for `horizon + 1` steps over 3 x the states
    /// solved ([`Space::of_twins`]). [`Policy::bytes`] on the paper's
    /// pathway,
    /// and what [`Policy::table_bytes`] of the policy [`Policy::solve`]
    /// solves is.
    pub fn bytes_in(shape: Shape, twins: &Twins, horizon: u32) -> u64 {
        let states = Space::of_twins(shape, twins).len() as u64;
        states
            .saturating_mul(u64::from(horizon) + 1)
            .saturating_mul(8 * 3)
    }

    /// Solves the patient's finite-horizon, undiscounted MDP by backward
    /// induction over every `(t, h, resource state)`, one state per class
    /// of twins ([`Twins`]).
    pub fn solve(model: &PatientModel, horizon: u32) -> Policy {
        let twins = Twins::of_model(model);
        let space = Space::of_twins(model.shape(), &twins);
        let tables = Tables::of(model, &space, &twins, |_, s| {
            Health::ALL.map(|h| model.obtention.p(h, s.case()))
        });
        Policy::induct(model, horizon, space, twins, tables, &[])
    }

    /// Solves the MDP with the obtention belief `beliefs` in place of the
    /// model's own (`agent::belief`): `beliefs.p[s][h]` for resource state
    /// `s` of the pathway's [`Space`] (the belief for one copy; the solver
    /// applies [`with_copies`]). With [`ObtentionTable::of_model`] it is
    /// [`Policy::solve`], bit for bit; any other table is solved over
    /// every state (a table need not be the same for twins).
    pub fn solve_with(model: &PatientModel, horizon: u32, beliefs: &ObtentionTable) -> Policy {
        let tau = horizon as usize;
        let timed = beliefs.by_step.len() >= tau && tau > 0;
        let bits = |p: &[[f64; 3]]| -> Vec<[u64; 3]> {
            p.iter().map(|row| row.map(f64::to_bits)).collect()
        };
        if !timed && bits(&beliefs.p) == bits(&ObtentionTable::of_model(model).p) {
            return Policy::solve(model, horizon);
        }
        let twins = Twins::none();
        let space = Space::of(model.shape());
        let tables = Tables::of(model, &space, &twins, |i, _| beliefs.p[i]);
        let by_step = if timed { &beliefs.by_step[..] } else { &[] };
        Policy::induct(model, horizon, space, twins, tables, by_step)
    }

    /// A policy whose `V` is given rather than solved: `value(t, s, h)`
    /// for own steps `t` in `0..=horizon`, states `s` in the pathway's
    /// [`Space`] order (every state, no twins) and health index `h`. The
    /// regret and `Q` are read off it by the rule every policy's bids
    /// follow ([`Policy::bids`]); a priced patient
    /// (`crate::priced::PricedProblem::policy`) bids from one.
    pub fn with_values(
        model: &PatientModel,
        horizon: u32,
        value: impl Fn(u32, usize, usize) -> f64,
    ) -> Policy {
        let twins = Twins::none();
        let space = Space::of(model.shape());
        let tables = Tables::of(model, &space, &twins, |_, _| [0.0; 3]);
        let n = space.len();
        let tau = horizon as usize;
        let mut table = vec![0.0; (tau + 1) * 3 * n];
        for t in 0..=tau {
            let back = tau - t;
            for h in 0..3 {
                for s in 0..n {
                    table[(back * 3 + h) * n + s] = value(t as u32, s, h);
                }
            }
        }
        Policy::from_tables(model, horizon, space, twins, tables, table)
    }

    /// A policy of `model` over `space` from its lookups and its `V`
    /// (laid out as the type's docs say): every constructor ends here.
    fn from_tables(
        model: &PatientModel,
        horizon: u32,
        space: Space,
        twins: Twins,
        tables: Tables,
        value: Vec<f64>,
    ) -> Policy {
        Policy {
            k: model.k(),
            horizon,
            space,
            twins,
            resources: model.pathway.clone(),
            eligible: tables.eligible,
            offsets: tables.offsets,
            granted: tables.granted,
            not_granted: tables.not_granted,
            category: tables.category,
            rows: tables.rows,
            discharge: tables.discharge,
            value,
        }
    }

    /// The backward induction over `space` (canonical under `twins`), with
    /// the beliefs of `tables` or, when `by_step` is not empty, of
    /// `by_step[t]` (indexed by `space`'s states).
    ///
    /// Every number is computed by the same floating-point operations, in
    /// the same order, as the recursion written plainly over every state
    /// (the test module's `reference`); what is arranged for speed is only
    /// where they are read from and when: the successors, categories and
    /// beliefs are looked up once per solve, `W_{t+1}` is copied per step
    /// into a buffer indexed `[s][h']` (the discharge cell zeroed) so that
    /// a successor's three values are adjacent, the three health levels of
    /// a state share those reads, and the states that differ by twins are
    /// solved once.
    fn induct(
        model: &PatientModel,
        horizon: u32,
        space: Space,
        twins: Twins,
        tables: Tables,
        by_step: &[Vec<[f64; 3]>],
    ) -> Policy {
        let n_states = space.len();
        let n_options = tables.options.len();
        let layer = 3 * n_states;
        let tau = horizon as usize;
        let timed = !by_step.is_empty();

        let mut value = vec![0.0; (tau + 1) * layer];
        // The regrets of the state being solved, per pair and `h`: they
        // are needed only for its `V_t` (the bids recompute them).
        let widest = (0..n_states)
            .map(|s| (tables.offsets[s + 1] - tables.offsets[s]) as usize)
            .max()
            .unwrap_or(0);
        let mut regrets = vec![[0.0; 3]; widest];
        // `W_{t+1}(h', s')` at `3 s' + h'`: zero in the discharge state.
        let mut w = vec![0.0; layer];
        let discharge = 3 * tables.discharge + Health::Healthy.index();
        // Per `h` and eligible pair, the state's pairs (local indices) in
        // the iterative auction's order at the step solved last: the order
        // moves little from one step to the next, so sorting it again is
        // mostly a check.
        let mut order: Vec<u8> = Vec::with_capacity(3 * n_options);
        for _ in 0..3 {
            for s in 0..n_states {
                order.extend(0..(tables.offsets[s + 1] - tables.offsets[s]) as u8);
            }
        }
        let mut keys: Vec<(u64, ResourceId)> = Vec::new();

        for t in (0..tau).rev() {
            // `V_{t+1}` is the layer before `V_t`'s (the type's docs).
            let back = tau - 1 - t;
            let (head, tail) = value.split_at_mut((back + 1) * layer);
            let next = &head[back * layer..];
            let now = &mut tail[..layer];
            for (s, cell) in w.chunks_exact_mut(3).enumerate() {
                cell[0] = next[s];
                cell[1] = next[n_states + s];
                cell[2] = next[2 * n_states + s];
            }
            w[discharge] = 0.0;
            let by_step = if timed { Some(&by_step[t]) } else { None };

            for s in 0..n_states {
                let rows = &tables.rows[tables.category[s] as usize];
                let n = 3 * tables.not_granted[s] as usize;
                let wn = [w[n], w[n + 1], w[n + 2]];
                let mut resign = [0.0; 3];
                for (h, out) in resign.iter_mut().enumerate() {
                    for h2 in 0..3 {
                        *out += rows[h][h2] * (REWARD[h][h2] + wn[h2]);
                    }
                }
                let (from, to) = (tables.offsets[s] as usize, tables.offsets[s + 1] as usize);
                if from == to {
                    for (h, &v) in resign.iter().enumerate() {
                        now[h * n_states + s] = v;
                    }
                    continue;
                }
                let regrets = &mut regrets[..to - from];
                for (e, out) in (from..to).zip(regrets.iter_mut()) {
                    let g = 3 * tables.granted[e] as usize;
                    let wg = [w[g], w[g + 1], w[g + 2]];
                    // `Policy::pair`'s operations, in its order.
                    let diff = [wg[0] - wn[0], wg[1] - wn[1], wg[2] - wn[2]];
                    for (h, out) in out.iter_mut().enumerate() {
                        let row = rows[h];
                        let mut reg = 0.0;
                        for h2 in 0..3 {
                            reg += row[h2] * diff[h2];
                        }
                        *out = reg;
                    }
                }
                for (h, &resign) in resign.iter().enumerate() {
                    let p = |e: usize| match by_step {
                        Some(p) => with_copies(p[s][h], tables.copies[e]),
                        None => tables.p[e][h],
                    };
                    now[h * n_states + s] = if to - from == 1 {
                        // One eligible resource: docs/model.md §4.2's
                        // E_resign + p regret.
                        let bid = resign + p(from) * regrets[0][h];
                        bid.max(resign)
                    } else {
                        // The iterative auction's order: the best regret
                        // first, then the next if that one is lost.
                        keys.clear();
                        keys.extend(
                            regrets
                                .iter()
                                .zip(&tables.options[from..to])
                                .map(|(reg, &r)| (rank_key(reg[h]), r)),
                        );
                        let order = &mut order[h * n_options + from..h * n_options + to];
                        sort_ranked(order, &keys);
                        let mut lost = 1.0;
                        let mut gain = 0.0;
                        for &i in order.iter() {
                            if keys[i as usize].0 == 0 {
                                break;
                            }
                            let e = from + i as usize;
                            let (reg, p) = (regrets[i as usize][h], p(e));
                            gain += lost * p * reg;
                            lost *= 1.0 - p;
                        }
                        (resign + gain).max(resign)
                    };
                }
            }
        }
        Policy::from_tables(model, horizon, space, twins, tables, value)
    }

    pub fn horizon(&self) -> u32 {
        self.horizon
    }

    /// The bytes of this policy's table: `V`, each an `f64`
    /// ([`Policy::bytes`] on the paper's pathway, docs/model.md §2.2,
    /// [`Policy::bytes_in`] on any).
    pub fn table_bytes(&self) -> u64 {
        8 * self.value.len() as u64
    }

    pub fn k(&self) -> u32 {
        self.k
    }

    /// The resource states this policy is solved over.
    pub fn space(&self) -> &Space {
        &self.space
    }

    /// The twins this policy's states are canonical under.
    pub fn twins(&self) -> &Twins {
        &self.twins
    }

    /// The index of `state`'s class in the solved states.
    fn state(&self, state: ResourceState) -> usize {
        self.space
            .index(self.twins.canonical(state))
            .unwrap_or_else(|| panic!("{state:?} is not a state of this pathway"))
    }

    fn idx(&self, t: u32, health: Health, state: ResourceState) -> usize {
        let back = self
            .horizon
            .checked_sub(t)
            .expect("t is within the horizon") as usize;
        (back * 3 + health.index()) * self.space.len() + self.state(state)
    }

    /// `V_t(h, s)` for `t` in `0..=tau`, as the backward induction computed
    /// it. In the discharge state the patient earns nothing any more; the
    /// recursion reads it as zero there ([`Policy::earnings`]).
    pub fn value(&self, t: u32, health: Health, state: ResourceState) -> f64 {
        self.value[self.idx(t, health, state)]
    }

    /// What a patient in this state can still expect to earn: `V_t`, or zero
    /// once discharged.
    pub fn earnings(&self, t: u32, health: Health, state: ResourceState) -> f64 {
        if is_discharge(health, state, self.k) {
            0.0
        } else {
            self.value(t, health, state)
        }
    }

    /// `W_{t+1}(h', s)` for the three `h'` from `next`, `V_{t+1}`'s
    /// layer, as the backward induction read it: zero in the discharge
    /// state.
    #[inline]
    fn next(&self, next: &[f64], s: usize) -> [f64; 3] {
        let n = self.space.len();
        let mut w = [next[s], next[s + n], next[s + 2 * n]];
        if s == self.discharge {
            w[Health::Healthy.index()] = 0.0;
        }
        w
    }

    /// Per eligible resource at `(t, h, s)`, by position (none at or past
    /// the horizon): the resource, its regret, and what its `Q` needs
    /// (`W_{t+1}` with the grant, the row and `h`, for `Grant::q`). Computed
    /// from `V_{t+1}` by the backward induction's operations in its order
    /// ([`Policy::solve_with`]), so the same numbers to the bit.
    #[inline]
    fn options_at(
        &self,
        t: u32,
        health: Health,
        state: ResourceState,
    ) -> impl Iterator<Item = (ResourceId, f64, Grant)> + '_ {
        let s = self.state(state);
        let layer = 3 * self.space.len();
        // The state's eligible positions, and its class's canonical
        // state's, whose pairs the tables list.
        let canonical = self.eligible[s];
        let (eligible, next) = if t < self.horizon {
            let back = (self.horizon - 1 - t) as usize;
            (
                self.twins.eligible_from(state, canonical),
                &self.value[back * layer..(back + 1) * layer],
            )
        } else {
            (0, &self.value[..0])
        };
        let from = self.offsets[s] as usize;
        let h = health.index();
        let row = self.rows[self.category[s] as usize][h];
        let wn = if eligible != 0 {
            self.next(next, self.not_granted[s] as usize)
        } else {
            [0.0; 3]
        };
        positions(eligible).map(move |own| {
            // A twin's pair is any eligible twin's of the canonical state:
            // they are equal to the bit. The resource is the position's own.
            let class = self.twins.class_of(own);
            let j = if class == 0 {
                own
            } else {
                (canonical & class).trailing_zeros()
            };
            let e = from + (canonical & ((1u64 << j) - 1)).count_ones() as usize;
            let wg = self.next(next, self.granted[e] as usize);
            let diff = [wg[0] - wn[0], wg[1] - wn[1], wg[2] - wn[2]];
            let mut reg = 0.0;
            for h2 in 0..3 {
                reg += row[h2] * diff[h2];
            }
            (self.resources[own as usize], reg, Grant { wg, row, h })
        })
    }

    /// `(resource, regret, Q)` of every eligible resource at `(t, h, s)`,
    /// by position.
    fn pairs(
        &self,
        t: u32,
        health: Health,
        state: ResourceState,
    ) -> impl Iterator<Item = (ResourceId, f64, f64)> + '_ {
        self.options_at(t, health, state)
            .map(|(r, reg, grant)| (r, reg, grant.q()))
    }

    /// The expected regret of not receiving the first eligible resource
    /// (on a chain, the eligible resource) at step `t < tau`, or `None`
    /// when nothing is eligible.
    pub fn regret(&self, t: u32, health: Health, state: ResourceState) -> Option<f64> {
        self.pairs(t, health, state).next().map(|(_, reg, _)| reg)
    }

    /// The expected value `Q` of receiving the first eligible resource at
    /// step `t < tau`, or `None` when nothing is eligible.
    pub fn q(&self, t: u32, health: Health, state: ResourceState) -> Option<f64> {
        self.pairs(t, health, state).next().map(|(_, _, q)| q)
    }

    /// The agent's bid amount at step `t` on its first eligible resource:
    /// `None` (resign) unless one is eligible and its regret is positive;
    /// otherwise the regret or `Q`.
    pub fn bid(&self, kind: BidKind, t: u32, health: Health, state: ResourceState) -> Option<f64> {
        self.bids(kind, t, health, state).next().map(|(_, a)| a)
    }

    /// Every bid the agent makes at step `t`: `(resource, amount)` for each
    /// eligible resource whose regret is positive, by pathway position; the
    /// amount is the regret or `Q`.
    #[inline]
    pub fn bids(
        &self,
        kind: BidKind,
        t: u32,
        health: Health,
        state: ResourceState,
    ) -> impl Iterator<Item = (ResourceId, f64)> + '_ {
        self.options_at(t, health, state)
            .filter(|&(_, reg, _)| reg > 0.0)
            .map(move |(r, reg, grant)| {
                let amount = match kind {
                    BidKind::Regret => reg,
                    BidKind::Value => grant.q(),
                };
                (r, amount)
            })
    }
}

/// What `Q` of a resource at `(t, h, s)` is computed from: `W_{t+1}` in
/// the state after the grant, `P(. | h, category)` and `h`.
#[derive(Clone, Copy)]
struct Grant {
    wg: [f64; 3],
    row: [f64; 3],
    h: usize,
}

impl Grant {
    /// `Q`: the backward induction's sum, in its order.
    fn q(&self) -> f64 {
        let mut q_val = 0.0;
        for ((&p, &r), &w) in self.row.iter().zip(&REWARD[self.h]).zip(&self.wg) {
            q_val += p * (r + w);
        }
        q_val
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{HealthModel, ObtentionModel};

    /// What the plain recursion computes: `V` in the policy's layout, and
    /// every regret and `Q`, indexed `((tau - 1 - t) * E + e) * 3 + h`.
    struct Reference {
        space: Space,
        offsets: Vec<u32>,
        options: Vec<ResourceId>,
        value: Vec<f64>,
        regret: Vec<f64>,
        q: Vec<f64>,
    }

    /// The solver as first written, kept as the plain statement of the
    /// recursion that [`Policy::solve_with`] and the bids read off it must
    /// reproduce bit for bit: one `(h, s)` at a time, each option's
    /// successors read where `V_{t+1}` keeps them, the regrets ranked by
    /// the standard library's sort, the regret and `Q` of every `(t, h,
    /// s)` and option stored.
    fn reference(model: &PatientModel, horizon: u32, beliefs: &ObtentionTable) -> Reference {
        let k = model.k();
        let shape = model.shape();
        let space = Space::of(shape);
        let n_states = space.len();
        let layer = 3 * n_states;
        let tau = horizon as usize;

        // Per resource state, precomputed once: its category's rows, its
        // successors, and each eligible resource's successor and belief.
        struct Option_ {
            granted: usize,
            resource: ResourceId,
            copies: u32,
        }
        struct StateInfo {
            rows: [[f64; 3]; 3],
            not_granted: usize,
            p: [f64; 3],
        }
        let successor = |s: ResourceState| space.index(s).expect("the space is closed");
        let mut offsets = Vec::with_capacity(n_states + 1);
        let mut opts: Vec<Option_> = Vec::new();
        let infos: Vec<StateInfo> = space
            .states()
            .iter()
            .enumerate()
            .map(|(i, &s)| {
                let category = s.category(k);
                let rows = Health::ALL.map(|h| model.health.row(h, category));
                offsets.push(opts.len() as u32);
                let eligible = s.eligible(shape);
                for j in positions(eligible) {
                    opts.push(Option_ {
                        granted: successor(s.advance_in(shape, Some(j))),
                        resource: model.pathway[j as usize],
                        copies: model.copies(j),
                    });
                }
                StateInfo {
                    rows,
                    not_granted: successor(s.advance_in(shape, None)),
                    p: if eligible == 0 {
                        [0.0; 3]
                    } else {
                        beliefs.p[i]
                    },
                }
            })
            .collect();
        offsets.push(opts.len() as u32);
        let n_options = opts.len();
        let mut value = vec![0.0; (tau + 1) * layer];
        let mut regret = vec![f64::NAN; tau * 3 * n_options];
        let mut q = vec![f64::NAN; tau * 3 * n_options];
        let discharge = successor(ResourceState {
            had: shape.all(),
            have: None,
        });

        // A state's positive regrets, best first, with their beliefs.
        let mut ranked: Vec<(f64, ResourceId, f64)> = Vec::new();
        let timed = beliefs.by_step.len() >= tau && tau > 0;
        for t in (0..tau).rev() {
            let (now, next) = value.split_at_mut((t + 1) * layer);
            let now = &mut now[t * layer..];
            let next = &next[..layer];
            // W_{t+1}(h', s'): zero in the discharge state.
            let w = |h2: usize, s2: usize| {
                if h2 == Health::Healthy.index() && s2 == discharge {
                    0.0
                } else {
                    next[h2 * n_states + s2]
                }
            };
            for (h, reward_row) in REWARD.iter().enumerate() {
                for (s, info) in infos.iter().enumerate() {
                    let row = info.rows[h];
                    let n = info.not_granted;
                    let mut resign = 0.0;
                    for (h2, &prob) in row.iter().enumerate() {
                        resign += prob * (reward_row[h2] + w(h2, n));
                    }
                    let idx = h * n_states + s;
                    let (from, to) = (offsets[s] as usize, offsets[s + 1] as usize);
                    if from == to {
                        now[idx] = resign;
                        continue;
                    }
                    let p = if timed {
                        beliefs.by_step[t][s][h]
                    } else {
                        info.p[h]
                    };
                    ranked.clear();
                    for (e, opt) in opts[from..to].iter().enumerate() {
                        let g = opt.granted;
                        let mut reg = 0.0;
                        let mut q_val = 0.0;
                        for (h2, &prob) in row.iter().enumerate() {
                            reg += prob * (w(h2, g) - w(h2, n));
                            q_val += prob * (reward_row[h2] + w(h2, g));
                        }
                        let cell = (t * n_options + from + e) * 3 + h;
                        regret[cell] = reg;
                        q[cell] = q_val;
                        ranked.push((reg, opt.resource, with_copies(p, opt.copies)));
                    }
                    now[idx] = if let [(reg, _, p)] = ranked[..] {
                        // One eligible resource: docs/model.md §4.2's
                        // E_resign + p regret.
                        let bid = resign + p * reg;
                        bid.max(resign)
                    } else {
                        // The iterative auction's order: the best regret
                        // first, then the next if that one is lost.
                        ranked.retain(|&(reg, _, _)| reg > 0.0);
                        ranked.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
                        let mut lost = 1.0;
                        let mut gain = 0.0;
                        for &(reg, _, p) in &ranked {
                            gain += lost * p * reg;
                            lost *= 1.0 - p;
                        }
                        (resign + gain).max(resign)
                    };
                }
            }
        }
        // Into the policy's layout: the steps backwards.
        let backwards = |table: Vec<f64>, layer: usize| -> Vec<f64> {
            table
                .chunks(layer.max(1))
                .rev()
                .flatten()
                .copied()
                .collect()
        };
        Reference {
            space,
            offsets,
            options: opts.iter().map(|o| o.resource).collect(),
            value: backwards(value, layer),
            regret: backwards(regret, 3 * n_options),
            q: backwards(q, 3 * n_options),
        }
    }

    fn tiny(p: f64) -> PatientModel {
        PatientModel {
            condition: 0,
            criticality: 1.5,
            pathway: vec![0],
            health: HealthModel {
                weights: [
                    [0.6, 0.3, 0.1], // AllHad
                    [0.5, 0.3, 0.2], // AllHadOrHave
                    [0.2, 0.3, 0.5], // AllNeed
                    [0.2, 0.4, 0.4], // Partial (unused with K = 1)
                ],
            },
            obtention: ObtentionModel { p: [[p, p]; 3] },
            after: Vec::new(),
            durations: Vec::new(),
            copies: Vec::new(),
        }
    }

    const NEED: ResourceState = ResourceState::chain(0, false);
    const HAVE: ResourceState = ResourceState::chain(0, true);
    const HAD: ResourceState = ResourceState::chain(1, false);

    /// K = 1, tau = 2, worked by hand.
    ///
    /// At t = 1 every W_2 is 0, so V_1 is the expected one-step reward and
    /// the regret is 0. From Sick the AllNeed row is (0.2, 0.3, 0.5), so
    /// V_1(Sick, need) = 0.2*15 + 0.3*0 + 0.5*(-5) = 0.5.
    /// V_1(h, have) uses AllHadOrHave (0.5, 0.3, 0.2) permuted per h:
    ///   Healthy (0.5, 0.2, 0.3): 5 - 1 - 3 = 1.0
    ///   Sick    (0.5, 0.3, 0.2): 7.5 + 0 - 1 = 6.5
    ///   Critical (0.3, 0.5, 0.2): 1.5 + 0 - 1 = 0.5
    /// V_1(h, need) with AllNeed (0.2, 0.3, 0.5):
    ///   Healthy (0.2, 0.5, 0.3): 2 - 2.5 - 3 = -3.5
    ///   Sick    0.5 (above)
    ///   Critical (0.3, 0.2, 0.5): 1.5 + 0 - 2.5 = -1.0
    /// At t = 0 from Sick, need: g = have, n = need;
    ///   regret = 0.2*(1.0 - (-3.5)) + 0.3*(6.5 - 0.5) + 0.5*(0.5 - (-1.0))
    ///          = 0.9 + 1.8 + 0.75 = 3.45
    ///   E_resign = 0.5 + (0.2*(-3.5) + 0.3*0.5 + 0.5*(-1.0)) = 0.5 - 1.05 = -0.55
    ///   Q = E_resign + regret = 2.9
    ///   V_0 = E_resign + p * regret.
    #[test]
    fn hand_computed_values_for_k1_tau2() {
        let p = 0.4;
        let policy = Policy::solve(&tiny(p), 2);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(policy.value(1, Health::Sick, NEED), 0.5));
        assert!(close(policy.value(1, Health::Healthy, HAVE), 1.0));
        assert!(close(policy.value(1, Health::Sick, HAVE), 6.5));
        assert!(close(policy.value(1, Health::Critical, HAVE), 0.5));
        assert!(close(policy.value(1, Health::Healthy, NEED), -3.5));
        assert!(close(policy.value(1, Health::Critical, NEED), -1.0));
        assert_eq!(policy.regret(1, Health::Sick, NEED), Some(0.0));
        let regret = policy.regret(0, Health::Sick, NEED).expect("eligible");
        assert!(close(regret, 3.45), "{regret}");
        let q = policy.q(0, Health::Sick, NEED).expect("eligible");
        assert!(close(q, 2.9), "{q}");
        assert!(close(policy.value(0, Health::Sick, NEED), -0.55 + p * 3.45));
        // Nothing is eligible once the resource is held or had.
        assert_eq!(policy.regret(0, Health::Sick, HAVE), None);
        assert_eq!(policy.q(0, Health::Sick, HAD), None);
        // V_tau = 0.
        assert_eq!(policy.value(2, Health::Sick, NEED), 0.0);
        // The discharge state earns nothing.
        assert_eq!(policy.earnings(1, Health::Healthy, HAD), 0.0);
    }

    #[test]
    fn bids_follow_the_sign_of_the_regret() {
        let policy = Policy::solve(&tiny(0.4), 2);
        assert_eq!(
            policy.bid(BidKind::Regret, 0, Health::Sick, NEED),
            policy.regret(0, Health::Sick, NEED)
        );
        assert_eq!(
            policy.bid(BidKind::Value, 0, Health::Sick, NEED),
            policy.q(0, Health::Sick, NEED)
        );
        // At the last step the regret is zero: resign.
        assert_eq!(policy.bid(BidKind::Regret, 1, Health::Sick, NEED), None);
        assert_eq!(policy.bid(BidKind::Value, 1, Health::Sick, NEED), None);
    }

    fn random_model() -> impl proptest::strategy::Strategy<Value = (PatientModel, u32)> {
        use proptest::prelude::*;
        let simplex = || {
            proptest::array::uniform3(0.01f64..1.0).prop_map(|w| {
                let sum: f64 = w.iter().sum();
                w.map(|x| x / sum)
            })
        };
        (
            1u32..5,
            2u32..12,
            proptest::array::uniform4(simplex()),
            proptest::array::uniform3(proptest::array::uniform2(0.0f64..1.0)),
        )
            .prop_map(|(k, tau, weights, p)| {
                let model = PatientModel {
                    condition: 0,
                    criticality: 1.0,
                    pathway: (0..k).collect(),
                    health: HealthModel { weights },
                    obtention: ObtentionModel { p },
                    after: Vec::new(),
                    durations: Vec::new(),
                    copies: Vec::new(),
                };
                (model, tau)
            })
    }

    /// `E_resign` straight from docs/model.md §4.2, from `V_{t+1}`.
    fn resign_value(
        policy: &Policy,
        model: &PatientModel,
        t: u32,
        h: Health,
        s: ResourceState,
    ) -> f64 {
        let k = model.k();
        let n = s.advance(false);
        let row = model.health.row(h, s.category(k));
        Health::ALL
            .iter()
            .map(|&h2| {
                row[h2.index()] * (REWARD[h.index()][h2.index()] + policy.earnings(t + 1, h2, n))
            })
            .sum()
    }

    /// The paper's chain (docs/model.md §2.2) written as a general partial
    /// order (every position
    /// after the one before) takes the general path through the solver:
    /// the values and bids must be the chain path's to the bit.
    #[test]
    fn the_general_solver_is_specs_on_a_chain() {
        use proptest::strategy::{Strategy, ValueTree};
        let mut runner = proptest::test_runner::TestRunner::deterministic();
        for _ in 0..20 {
            let (model, tau) = random_model()
                .new_tree(&mut runner)
                .expect("a model")
                .current();
            let mut general = model.clone();
            general.after = (0..model.k())
                .map(|j| if j == 0 { 0 } else { 1 << (j - 1) })
                .collect();
            assert!(!general.shape().is_spec());
            let (a, b) = (Policy::solve(&model, tau), Policy::solve(&general, tau));
            assert_eq!(b.space().len(), ResourceState::count(model.k()));
            for t in 0..=tau {
                for h in Health::ALL {
                    for s in ResourceState::all(model.k()) {
                        assert_eq!(a.value(t, h, s).to_bits(), b.value(t, h, s).to_bits());
                        for kind in [BidKind::Regret, BidKind::Value] {
                            let x: Vec<_> = a.bids(kind, t, h, s).collect();
                            let y: Vec<_> = b.bids(kind, t, h, s).collect();
                            assert_eq!(x, y, "t={t} {h:?} {s:?}");
                        }
                    }
                }
            }
        }
    }

    /// Two unordered positions, one copy each, then two copies of the
    /// first: `V` is `E_resign` plus the chance-weighted regrets in the
    /// iterative auction's order, and a second copy raises the belief to
    /// `1 - (1 - p)^2`.
    #[test]
    fn several_eligible_resources_are_valued_as_the_auction_plays_them() {
        let mut model = tiny(0.4);
        model.pathway = vec![3, 1];
        model.after = vec![0, 0];
        for copies in [vec![], vec![2, 1]] {
            model.copies = copies.clone();
            let tau = 4;
            let policy = Policy::solve(&model, tau);
            let s = ResourceState::START;
            for t in 0..tau - 1 {
                for h in Health::ALL {
                    let bids: Vec<_> = policy.bids(BidKind::Regret, t, h, s).collect();
                    let regret = |r| bids.iter().find(|&&(x, _)| x == r).map_or(0.0, |&(_, a)| a);
                    let p = |r| {
                        let j = model.position_of(r).expect("on the pathway");
                        with_copies(0.4, model.copies(j))
                    };
                    let mut ranked: Vec<_> = bids.clone();
                    ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
                    let mut lost = 1.0;
                    let mut gain = 0.0;
                    for &(r, _) in &ranked {
                        gain += lost * p(r) * regret(r);
                        lost *= 1.0 - p(r);
                    }
                    let n = s.advance_in(model.shape(), None);
                    let row = model.health.row(h, s.category(2));
                    let resign: f64 = Health::ALL
                        .iter()
                        .map(|&h2| {
                            row[h2.index()]
                                * (REWARD[h.index()][h2.index()] + policy.earnings(t + 1, h2, n))
                        })
                        .sum();
                    let v = policy.value(t, h, s);
                    assert!(
                        (v - (resign + gain)).abs() < 1e-9,
                        "t={t} {h:?}: {v} vs {}",
                        resign + gain
                    );
                    assert!(bids.len() <= 2);
                }
            }
            // Both are eligible at the start, early enough to matter.
            assert_eq!(
                policy
                    .bids(BidKind::Regret, 0, Health::Sick, ResourceState::START)
                    .count(),
                2
            );
        }
        assert_eq!(with_copies(0.4, 1).to_bits(), 0.4f64.to_bits());
        assert!((with_copies(0.4, 2) - 0.64).abs() < 1e-12);
    }

    /// A use of three steps: while it lasts the patient has nothing to bid
    /// for, and its value there is the value of waiting.
    #[test]
    fn a_busy_patient_bids_for_nothing() {
        let mut model = tiny(0.5);
        model.pathway = vec![0, 1];
        model.durations = vec![3, 1];
        model.after = vec![0, 0b1];
        let policy = Policy::solve(&model, 8);
        let s = ResourceState::START.advance_in(model.shape(), Some(0));
        assert!(s.busy());
        assert_eq!(policy.bids(BidKind::Regret, 1, Health::Sick, s).count(), 0);
        assert_eq!(policy.regret(1, Health::Sick, s), None);
        let last = s
            .advance_in(model.shape(), None)
            .advance_in(model.shape(), None);
        assert!(!last.busy());
        assert!(
            policy.regret(3, Health::Sick, last).is_some(),
            "the next use can be granted on the last step of this one"
        );
    }

    /// A patient on a random pathway: a random order (each position after
    /// any subset of the earlier ones), uses of one to three steps, one to
    /// three copies, resources that may repeat (so that equal regrets tie
    /// on the resource), random health rows and beliefs, and the belief by
    /// the model, by state, or by state and step.
    fn random_general(
    ) -> impl proptest::strategy::Strategy<Value = (PatientModel, u32, ObtentionTable)> {
        use proptest::prelude::*;
        let simplex = || {
            proptest::array::uniform3(0.01f64..1.0).prop_map(|w| {
                let sum: f64 = w.iter().sum();
                w.map(|x| x / sum)
            })
        };
        (1u32..7, 0u32..10)
            .prop_flat_map(move |(k, tau)| {
                let n = k as usize;
                (
                    Just((k, tau)),
                    proptest::collection::vec(any::<u64>(), n),
                    proptest::collection::vec(1u32..4, n),
                    proptest::collection::vec(1u32..4, n),
                    proptest::collection::vec(0u32..4, n),
                    proptest::array::uniform4(simplex()),
                    proptest::array::uniform3(proptest::array::uniform2(0.0f64..1.0)),
                    0u8..3,
                    any::<u64>(),
                )
            })
            .prop_map(
                |((_, tau), after, durations, copies, pathway, weights, p, belief, seed)| {
                    let model = PatientModel {
                        condition: 0,
                        criticality: 1.0,
                        pathway,
                        health: HealthModel { weights },
                        obtention: ObtentionModel { p },
                        after: after
                            .iter()
                            .enumerate()
                            .map(|(j, m)| m & ((1u64 << j) - 1))
                            .collect(),
                        durations,
                        copies,
                    };
                    let mut table = ObtentionTable::of_model(&model);
                    // A cheap stream of numbers in [0, 1) from the seed.
                    let mut x = seed | 1;
                    let mut next = move || {
                        x ^= x << 13;
                        x ^= x >> 7;
                        x ^= x << 17;
                        (x >> 11) as f64 / (1u64 << 53) as f64
                    };
                    let states = table.p.len();
                    if belief >= 1 {
                        table.p = (0..states).map(|_| [next(), next(), next()]).collect();
                    }
                    if belief == 2 {
                        table.by_step = (0..tau)
                            .map(|_| (0..states).map(|_| [next(), next(), next()]).collect())
                            .collect();
                    }
                    (model, tau, table)
                },
            )
    }

    /// The bytes the budget counts for a pathway are the solved policy's,
    /// on the paper's chain (where they are [`Policy::bytes`]) and beyond
    /// it (docs/model.md §10.2).
    #[test]
    fn the_bytes_of_a_pathway_are_its_solved_tables() {
        use proptest::strategy::{Strategy, ValueTree};
        let mut runner = proptest::test_runner::TestRunner::deterministic();
        for _ in 0..100 {
            let (model, tau, _) = random_general()
                .new_tree(&mut runner)
                .expect("a model")
                .current();
            let solved = Policy::solve(&model, tau).table_bytes();
            assert_eq!(
                Policy::bytes_in(model.shape(), &Twins::of_model(&model), tau),
                solved,
                "{model:?}"
            );
        }
        for k in 0..8 {
            for tau in [0, 1, 7] {
                assert_eq!(
                    Policy::bytes_in(Shape::chain(k), &Twins::none(), tau),
                    Policy::bytes(k, tau)
                );
            }
        }
    }

    /// A solved policy's `V`, and every regret, `Q` and bid it computes,
    /// against the plain recursion's, to the bit.
    fn assert_same_bits(a: &Policy, b: &Reference) {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        if a.twins.is_empty() {
            // Without twins the solved states and tables are the plain
            // recursion's own.
            assert_eq!(a.space, b.space);
            assert_eq!(a.offsets, b.offsets);
            assert_eq!(bits(&a.value), bits(&b.value), "V");
        } else {
            assert!(a.space.len() < b.space.len(), "twins solve fewer states");
        }
        let n_options = b.options.len();
        let n_states = b.space.len();
        for t in 0..=a.horizon {
            for h in Health::ALL {
                for (i, &s) in b.space.states().iter().enumerate() {
                    let back = (a.horizon - t) as usize;
                    let want = b.value[(back * 3 + h.index()) * n_states + i];
                    assert_eq!(
                        a.value(t, h, s).to_bits(),
                        want.to_bits(),
                        "V at t={t} {h:?} {s:?}"
                    );
                    let pairs: Vec<_> = a.pairs(t, h, s).collect();
                    let (from, to) = (b.offsets[i] as usize, b.offsets[i + 1] as usize);
                    let expected: Vec<_> = if t < a.horizon {
                        let back = (a.horizon - 1 - t) as usize;
                        (from..to)
                            .map(|e| {
                                let cell = (back * n_options + e) * 3 + h.index();
                                (b.options[e], b.regret[cell], b.q[cell])
                            })
                            .collect()
                    } else {
                        Vec::new()
                    };
                    let triple_bits = |v: &[(ResourceId, f64, f64)]| {
                        v.iter()
                            .map(|&(r, x, y)| (r, x.to_bits(), y.to_bits()))
                            .collect::<Vec<_>>()
                    };
                    assert_eq!(
                        triple_bits(&pairs),
                        triple_bits(&expected),
                        "regret and Q at t={t} {h:?} {s:?}"
                    );
                    for kind in [BidKind::Regret, BidKind::Value] {
                        let got: Vec<_> = a
                            .bids(kind, t, h, s)
                            .map(|(r, x)| (r, x.to_bits()))
                            .collect();
                        let want: Vec<_> = expected
                            .iter()
                            .filter(|&&(_, reg, _)| reg > 0.0)
                            .map(|&(r, reg, q)| {
                                let amount = match kind {
                                    BidKind::Regret => reg,
                                    BidKind::Value => q,
                                };
                                (r, amount.to_bits())
                            })
                            .collect();
                        assert_eq!(got, want, "{kind:?} bids at t={t} {h:?} {s:?}");
                    }
                }
            }
        }
    }

    /// The solver arranged for speed is the plain recursion to the bit, on
    /// the paper's pathway and beyond it (docs/model.md §10.4). Guards the
    /// determinism standard: a
    /// reordered sum or a changed tie would move every figure.
    #[test]
    fn the_solver_is_the_plain_recursion_bit_for_bit() {
        use proptest::strategy::{Strategy, ValueTree};
        let mut runner = proptest::test_runner::TestRunner::deterministic();
        for _ in 0..300 {
            let (model, tau, table) = random_general()
                .new_tree(&mut runner)
                .expect("a model")
                .current();
            assert_same_bits(
                &Policy::solve_with(&model, tau, &table),
                &reference(&model, tau, &table),
            );
        }
        for _ in 0..50 {
            let (model, tau) = random_model()
                .new_tree(&mut runner)
                .expect("a model")
                .current();
            assert_same_bits(
                &Policy::solve(&model, tau),
                &reference(&model, tau, &ObtentionTable::of_model(&model)),
            );
        }
    }

    /// Pathways with twin positions (sparse orders, few durations, copies
    /// that differ, resources that repeat) are solved one state per class
    /// of twins, and every state's `V`, regret, `Q` and bids are the plain
    /// recursion's over every state, to the bit.
    #[test]
    fn twins_are_solved_once_and_answer_to_the_bit() {
        use proptest::strategy::{Strategy, ValueTree};
        let mut runner = proptest::test_runner::TestRunner::deterministic();
        let (mut twinned, mut partly) = (0, 0);
        for _ in 0..400 {
            let (mut model, tau, _) = random_general()
                .new_tree(&mut runner)
                .expect("a model")
                .current();
            let k = model.k() as usize;
            // One edge in four of the drawn ones, durations of 1 or 2.
            let thin = model
                .after
                .iter()
                .fold(0u64, |acc, &m| acc.rotate_left(7) ^ m);
            for (j, after) in model.after.iter_mut().enumerate() {
                *after &= thin.rotate_left(j as u32 * 11) & thin.rotate_left(j as u32 * 5 + 3);
            }
            for d in model.durations.iter_mut() {
                *d = 1 + (*d + 1) % 2;
            }
            let twins = Twins::of_model(&model);
            let policy = Policy::solve(&model, tau);
            if !twins.is_empty() {
                twinned += 1;
                let grouped = (0..k as u32).filter(|&j| twins.class_of(j) != 0).count();
                if grouped < k {
                    partly += 1;
                }
            }
            assert_eq!(policy.twins(), &twins);
            assert_same_bits(
                &policy,
                &reference(&model, tau, &ObtentionTable::of_model(&model)),
            );
        }
        assert!(
            twinned > 100 && partly > 50,
            "{twinned} with twins, {partly} with positions of no twin"
        );
    }

    proptest::proptest! {
        /// `Q - regret` is the value of not receiving (`E_resign`), and
        /// `V = max(E_bid, E_resign)` with `E_bid = E_resign + p * regret`.
        #[test]
        fn regret_and_value_are_consistent((model, tau) in random_model()) {
            let policy = Policy::solve(&model, tau);
            let k = model.k();
            for t in 0..tau {
                for h in Health::ALL {
                    for s in ResourceState::all(k) {
                        let resign = resign_value(&policy, &model, t, h, s);
                        let v = policy.value(t, h, s);
                        match (policy.regret(t, h, s), policy.q(t, h, s)) {
                            (Some(regret), Some(q)) => {
                                proptest::prop_assert!((q - regret - resign).abs() < 1e-9);
                                let p = model.obtention.p(h, s.obtention_case(k).expect("eligible"));
                                let bid = resign + p * regret;
                                proptest::prop_assert!((v - bid.max(resign)).abs() < 1e-9);
                            }
                            (None, None) => proptest::prop_assert!((v - resign).abs() < 1e-9),
                            other => proptest::prop_assert!(false, "regret and Q disagree: {:?}", other),
                        }
                    }
                }
            }
        }

        /// With `p = 0` a bid never wins, so bidding and resigning are worth
        /// the same and `V` is the value of resigning everywhere.
        #[test]
        fn zero_obtention_makes_bidding_and_resigning_equal((mut model, tau) in random_model()) {
            model.obtention.p = [[0.0; 2]; 3];
            let policy = Policy::solve(&model, tau);
            for t in 0..tau {
                for h in Health::ALL {
                    for s in ResourceState::all(model.k()) {
                        let resign = resign_value(&policy, &model, t, h, s);
                        proptest::prop_assert!((policy.value(t, h, s) - resign).abs() < 1e-9);
                    }
                }
            }
        }
    }
}
