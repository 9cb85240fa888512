//! Solving one patient's MDP by backward induction.

use agent::learner::Learner;
use agent::Policy;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use protocol::market::MarketTotals;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scenario::world::prior::{draw_conditions, draw_patient};
use std::hint::black_box;

fn solve(c: &mut Criterion) {
    let mut group = c.benchmark_group("solve_patient");
    for (k, tau) in [(4u32, 40u32), (10, 500)] {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let conditions = draw_conditions(&mut rng, 4, k, k).expect("valid");
        let model = draw_patient(&mut rng, &conditions, 10).expect("valid");
        group.bench_with_input(
            BenchmarkId::new(format!("K={k}"), format!("tau={tau}")),
            &(model, tau),
            |b, (model, tau)| b.iter(|| Policy::solve(black_box(model), *tau)),
        );
    }
    group.finish();
}

/// Pathways beyond the paper's chain (docs/model.md §10.2): the
/// same K = 10, tau = 500 patient on a partial order drawn with precedence
/// q (0: the empty order, every position eligible from the start, the
/// most states a K = 10 pathway can have, whose positions are all twins
/// and solved as 21 classes), the chain with uses of 1 to 3 steps, and the
/// empty order with positions told apart by durations or by copies.
fn solve_general(c: &mut Criterion) {
    use scenario::world::prior::draw_precedence;
    let mut group = c.benchmark_group("solve_patient_general");
    let (k, tau) = (10u32, 500u32);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let conditions = draw_conditions(&mut rng, 4, k, k).expect("valid");
    let base = draw_patient(&mut rng, &conditions, 10).expect("valid");
    let mut cases = Vec::new();
    for q in [0.8, 0.5, 0.2, 0.0] {
        let mut model = base.clone();
        model.after = draw_precedence(&mut ChaCha8Rng::seed_from_u64(2), k, q);
        cases.push((format!("precedence={q}"), model));
    }
    let mut model = base.clone();
    model.durations = (0..k).map(|j| 1 + j % 3).collect();
    cases.push(("durations=1..3".to_string(), model));
    // The empty order with positions told apart: by durations (three
    // classes of twins), and by copies of 1 and 2 in the order of the
    // resource ids drawn (the twins a position with other copies splits).
    let mut model = base.clone();
    model.after = vec![0; k as usize];
    model.durations = (0..k).map(|j| 1 + j % 3).collect();
    cases.push(("precedence=0 durations=1..3".to_string(), model));
    let mut model = base.clone();
    model.after = vec![0; k as usize];
    model.copies = (0..k).map(|j| 1 + j % 2).collect();
    cases.push(("precedence=0 copies=1..2".to_string(), model));
    for (name, model) in cases {
        use agent::model::{Space, Twins};
        let all = Space::of(model.shape()).len();
        let solved = Space::of_twins(model.shape(), &Twins::of_model(&model)).len();
        let states = if solved == all {
            format!("{all}")
        } else {
            format!("{solved}of{all}")
        };
        let mib = Policy::solve(&model, tau).table_bytes() as f64 / f64::from(1 << 20);
        group.bench_with_input(
            BenchmarkId::new(
                format!("K={k} tau={tau}"),
                format!("{name} states={states} tables={mib:.1}MiB"),
            ),
            &model,
            |b, model| b.iter(|| Policy::solve(black_box(model), tau)),
        );
        // What writing a policy's tables costs alone: fresh memory of the
        // same size, every cell written once (the page faults and the
        // stores, no arithmetic). The floor under the solve.
        let cells = Policy::solve(&model, tau).table_bytes() as usize / 8;
        group.bench_with_input(
            BenchmarkId::new(
                format!("K={k} tau={tau}"),
                format!("{name} write {mib:.1}MiB"),
            ),
            &cells,
            |b, &cells| {
                b.iter(|| {
                    let mut tables = vec![0.0f64; black_box(cells)];
                    tables.iter_mut().for_each(|x| *x = 1.0);
                    tables
                })
            },
        );
    }
    group.finish();
}

/// A bid call (`Policy::bids`, what the simulator asks each patient once
/// a step): every `(h, s)` of the K = 10, tau = 500 patient at a few steps,
/// on the chain and on precedence 0.2; the time is per call.
fn bids(c: &mut Criterion) {
    use protocol::{BidKind, Health};
    use scenario::world::prior::draw_precedence;
    let mut group = c.benchmark_group("bids");
    let (k, tau) = (10u32, 500u32);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let conditions = draw_conditions(&mut rng, 4, k, k).expect("valid");
    let base = draw_patient(&mut rng, &conditions, 10).expect("valid");
    for q in [1.0, 0.2] {
        let mut model = base.clone();
        if q < 1.0 {
            model.after = draw_precedence(&mut ChaCha8Rng::seed_from_u64(2), k, q);
        }
        let policy = Policy::solve(&model, tau);
        let states = agent::model::Space::of(model.shape()).states().to_vec();
        let calls: Vec<_> = [0, 1, tau / 2, tau - 2]
            .into_iter()
            .flat_map(|t| {
                let states = &states;
                Health::ALL
                    .into_iter()
                    .flat_map(move |h| states.iter().map(move |&s| (t, h, s)))
            })
            .collect();
        let name = if q < 1.0 {
            format!("precedence={q}")
        } else {
            "chain".to_string()
        };
        for kind in [BidKind::Regret, BidKind::Value] {
            group.throughput(criterion::Throughput::Elements(calls.len() as u64));
            group.bench_function(
                BenchmarkId::new(format!("K={k} tau={tau}"), format!("{name} {kind:?}")),
                |b| {
                    b.iter(|| {
                        let mut sum = 0.0;
                        for &(t, h, s) in &calls {
                            for (_, a) in policy.bids(black_box(kind), t, h, s) {
                                sum += a;
                            }
                        }
                        sum
                    })
                },
            );
        }
    }
    group.finish();
}

/// A learning patient's step (`agent::learner::Learner::observe`): the
/// learned table from the market totals, and a solve when it moved.
fn observe(c: &mut Criterion) {
    let mut group = c.benchmark_group("learner_observe");
    for (k, tau) in [(4u32, 40u32), (10, 500)] {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let conditions = draw_conditions(&mut rng, 4, k, k).expect("valid");
        let model = draw_patient(&mut rng, &conditions, 10).expect("valid");
        let mut totals = MarketTotals::new(k);
        totals.bids.iter_mut().for_each(|b| *b = 400);
        totals.grants.iter_mut().for_each(|g| *g = 100);
        let mut learner = Learner::new(&model);
        learner.observe(&model, tau, &totals);
        group.bench_function(
            BenchmarkId::new(format!("K={k} tau={tau}"), "unmoved"),
            |b| b.iter(|| learner.observe(black_box(&model), tau, black_box(&totals))),
        );
        // Alternating totals: every call moves the grid value and solves.
        let mut other = totals.clone();
        other.grants.iter_mut().for_each(|g| *g = 300);
        let mut flip = false;
        group.bench_function(BenchmarkId::new(format!("K={k} tau={tau}"), "moved"), |b| {
            b.iter(|| {
                flip = !flip;
                let t = if flip { &other } else { &totals };
                learner.observe(black_box(&model), tau, t)
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).measurement_time(std::time::Duration::from_secs(3));
    targets = solve, solve_general, bids, observe
}
criterion_main!(benches);
