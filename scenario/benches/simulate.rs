//! One trial (N = 10, tau = 100) per mechanism, and the whole of
//! `scenarios/paper-a.toml` (9 sizes x 10 draws x 100 trials x 5 mechanisms).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use scenario::{sim::experiment, Method, Population, Scenario, Simulator};
use std::hint::black_box;
use std::path::Path;

fn paper_a() -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-a.toml");
    Scenario::load(&path).expect("paper-a.toml")
}

fn trial(c: &mut Criterion) {
    let s = paper_a();
    let point = s.point(10, 4, 4);
    assert_eq!(point.horizon, 100);
    let population = Population::draw(s.seed, point, 0).expect("valid");
    let mut group = c.benchmark_group("trial_N=10_tau=100");
    for method in Method::all() {
        let mut sim = Simulator::new();
        let mut t = 0;
        group.bench_function(BenchmarkId::from_parameter(method.name()), |b| {
            b.iter(|| {
                t = (t + 1) % 100;
                sim.run(black_box(&population), method, t, false)
                    .expect("runs")
                    .rewards
                    .len()
            })
        });
    }
    group.finish();
    c.bench_function("draw_and_solve_population_N=10_tau=100", |b| {
        b.iter(|| {
            Population::draw(s.seed, point, black_box(3))
                .expect("valid")
                .patients
                .len()
        })
    });
}

fn whole_paper_a(c: &mut Criterion) {
    let s = paper_a();
    let mut group = c.benchmark_group("paper-a");
    group.sample_size(10);
    group.bench_function("whole_run", |b| {
        b.iter(|| experiment::run(black_box(&s), &|_| {}).expect("runs").len())
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(std::time::Duration::from_secs(3));
    targets = trial, whole_paper_a
}
criterion_main!(benches);
