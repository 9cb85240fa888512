//! Solving one patient's MDP by backward induction.

use agent::belief::Learner;
use agent::prior::{draw_conditions, draw_patient};
use agent::Policy;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use protocol::market::MarketTotals;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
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

/// A learning patient's step (`agent::belief::Learner::observe`): the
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
    targets = solve, observe
}
criterion_main!(benches);
