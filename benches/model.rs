//! Criterion benchmark of the load model's hot path (one tension vector per frame).

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use tendonscope::model::{Configuration, LoadModel, Robot, SlackRule};

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("tensions");
    g.throughput(Throughput::Elements(1));
    for n in [4usize, 12] {
        let model = LoadModel::new(Robot::paper(n));
        let q = Configuration::from_degrees(37.0, 123.0, 157.2);
        let mut out = vec![0.0; n];
        g.bench_function(format!("tensions_into_n{n}"), |b| {
            b.iter(|| model.tensions_into(black_box(&q), &mut out).map(|_| out[0]))
        });
        g.bench_function(format!("tensions_alloc_n{n}"), |b| {
            b.iter(|| model.tensions(black_box(&q)))
        });
        g.bench_function(format!("jacobian_n{n}"), |b| {
            b.iter(|| model.jacobian(black_box(&q)))
        });
        g.bench_function(format!("no_slack_worst_n{n}"), |b| {
            b.iter(|| model.no_slack(black_box(0.6), black_box(2.0), SlackRule::WorstCase))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
