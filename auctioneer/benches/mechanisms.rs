//! One step of each mechanism for N = 10, 100 and 1000 patients, each bidding
//! on one of M = 10 resources (a linear pathway's single eligible resource),
//! and the paper's general case: every patient bidding on every resource.

use auctioneer::{Allocator, Mechanism};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use protocol::{Bid, Health, PublicAttributes};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

fn step_input(n: usize, m: usize, all_resources: bool) -> (Vec<Bid>, Vec<PublicAttributes>) {
    let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
    let mut bids = Vec::new();
    for p in 0..n as u32 {
        if all_resources {
            for r in 0..m as u32 {
                bids.push(Bid {
                    patient: p,
                    resource: r,
                    amount: rng.random_range(0.0..10.0),
                });
            }
        } else {
            bids.push(Bid {
                patient: p,
                resource: rng.random_range(0..m as u32),
                amount: rng.random_range(0.0..10.0),
            });
        }
    }
    let attrs = (0..n as u32)
        .map(|i| PublicAttributes {
            arrival: i,
            health: Health::ALL[rng.random_range(0..3)],
            criticality: rng.random_range(1.0..2.0),
        })
        .collect();
    (bids, attrs)
}

fn mechanisms(c: &mut Criterion) {
    let m = 10;
    for (label, all) in [("one_bid_each", false), ("bid_on_every_resource", true)] {
        let mut group = c.benchmark_group(format!("step_{label}"));
        for n in [10usize, 100, 1000] {
            let (bids, attrs) = step_input(n, m, all);
            for mech in Mechanism::ALL {
                let mut alloc = Allocator::new();
                group.bench_with_input(BenchmarkId::new(mech.name(), n), &n, |b, &n| {
                    b.iter(|| {
                        alloc
                            .allocate(mech, n, m, black_box(&bids), &attrs)
                            .expect("valid")
                            .len()
                    })
                });
            }
        }
        group.finish();
    }
}

/// The paper's claim is that the auction's time grows linearly in N and in
/// M: here N = 100 patients each bid on every one of M = 5, 50, 500
/// resources (N x M bids).
fn mechanisms_vs_resources(c: &mut Criterion) {
    let n = 100;
    let mut group = c.benchmark_group("step_vs_resources_N=100_bid_on_every_resource");
    for m in [5usize, 50, 500] {
        let (bids, attrs) = step_input(n, m, true);
        for mech in [Mechanism::RegretIterative, Mechanism::ValueIterative] {
            let mut alloc = Allocator::new();
            group.bench_with_input(BenchmarkId::new(mech.name(), m), &m, |b, &m| {
                b.iter(|| {
                    alloc
                        .allocate(mech, n, m, black_box(&bids), &attrs)
                        .expect("valid")
                        .len()
                })
            });
        }
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(1)).warm_up_time(std::time::Duration::from_millis(300));
    targets = mechanisms, mechanisms_vs_resources
}
criterion_main!(benches);
