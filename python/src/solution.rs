//! A patient's solved MDP as dense arrays, over the states
//! `scenario inspect --json` lists and with its numbers: `V` (the
//! expected future reward, 0 in the discharge state), the regret and `Q`.
//!
//! The axes are `(t, h, s)`: `t` the patient's own step in `0..tau`, `h`
//! the index in `protocol::Health::ALL` (healthy, sick, critical) and `s`
//! the index of the resource state in [`states`]. On the paper's pathway
//! (a chain, inspect's `had`/`have`) `s = had + have * (K + 1)`, the
//! `2K + 1` states of `agent::ResourceState::index`; otherwise every state
//! the pathway can reach (`agent::model::Space::of`). An entry inspect
//! does not list (a state not reachable at `t`) is NaN, and so is a regret
//! or `Q` inspect gives as null (nothing eligible, or discharged).
//!
//! On the paper's pathway the regret and `Q` are those of the one eligible
//! resource: `(tau, 3, S)`. Beyond it they are per pathway position,
//! `(tau, 3, S, K)`, and, like inspect's `bids`, only where the regret is
//! positive (the bids the patient makes); NaN elsewhere.

use agent::model::{is_discharge, positions, Space};
use agent::{Policy, ResourceState};
use protocol::{BidKind, Health};
use scenario::Population;

/// The arrays of one patient, flat in C order, with their shapes.
#[derive(Clone, Debug)]
pub struct Arrays {
    pub value: Vec<f64>,
    pub value_shape: Vec<usize>,
    pub regret: Vec<f64>,
    pub q: Vec<f64>,
    pub bid_shape: Vec<usize>,
}

/// Whether inspect prints this patient in the paper's form (`had`,
/// `have`, `regret`, `bid_value`).
pub fn is_chain(population: &Population, index: usize) -> bool {
    population.patients[index].is_spec() && population.arrivals[index] == 0
}

/// Every resource state of the patient, in the arrays' order.
pub fn states(population: &Population, index: usize) -> Vec<ResourceState> {
    let model = &population.patients[index];
    if is_chain(population, index) {
        ResourceState::all(model.k()).collect()
    } else {
        Space::of(model.shape()).states().to_vec()
    }
}

/// The arrays of patient `index` under `policy` (its draw's own, or one
/// a trial has given it).
pub fn arrays(population: &Population, index: usize, policy: &Policy) -> Arrays {
    let model = &population.patients[index];
    let k = model.k();
    let tau = population.horizon() as usize;
    let chain = is_chain(population, index);
    let states = states(population, index);
    let n = states.len();
    let kk = k as usize;
    let per = if chain { 1 } else { kk.max(1) };
    let mut value = vec![f64::NAN; tau * 3 * n];
    let mut regret = vec![f64::NAN; tau * 3 * n * per];
    let mut q = vec![f64::NAN; tau * 3 * n * per];
    let shape = model.shape();
    for t in 0..tau {
        for h in Health::ALL {
            for (si, &s) in states.iter().enumerate() {
                let listed = if chain {
                    s.reachable_at(t as u32, k)
                } else {
                    s.earliest(shape) <= t as u32
                };
                if !listed {
                    continue;
                }
                let cell = (t * 3 + h.index()) * n + si;
                value[cell] = policy.earnings(t as u32, h, s);
                if is_discharge(h, s, k) {
                    continue;
                }
                if chain {
                    if let Some(r) = policy.regret(t as u32, h, s) {
                        regret[cell] = r;
                    }
                    if let Some(v) = policy.q(t as u32, h, s) {
                        q[cell] = v;
                    }
                } else {
                    for (kind, out) in [(BidKind::Regret, &mut regret), (BidKind::Value, &mut q)] {
                        for (r, amount) in policy.bids(kind, t as u32, h, s) {
                            if let Some(j) = model.position_of(r) {
                                out[cell * per + j as usize] = amount;
                            }
                        }
                    }
                }
            }
        }
    }
    let bid_shape = if chain {
        vec![tau, 3, n]
    } else {
        vec![tau, 3, n, per]
    };
    Arrays {
        value,
        value_shape: vec![tau, 3, n],
        regret,
        q,
        bid_shape,
    }
}

/// A resource state as inspect writes it: `had` and `have` (0 or 1) on the
/// paper's pathway, the `Had` positions and the hold (`{"position",
/// "left"}` or null) beyond it.
pub fn state_json(chain: bool, s: ResourceState) -> serde_json::Value {
    if chain {
        let (had, have) = s.chain_parts();
        serde_json::json!({"had": had, "have": u8::from(have)})
    } else {
        serde_json::json!({
            "had": positions(s.had).collect::<Vec<_>>(),
            "have": s.have.map(|hold| serde_json::json!({"position": hold.position, "left": hold.left})),
        })
    }
}
