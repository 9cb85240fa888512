//! Solving one patient's MDP by backward induction.

use agent::prior::{draw_conditions, draw_patient};
use agent::Policy;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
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

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).measurement_time(std::time::Duration::from_secs(3));
    targets = solve
}
criterion_main!(benches);
