//! Criterion benchmark of the per-frame hot path: one stereo pair → one estimate.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use tendonscope::model::{LoadModel, Robot};
use tendonscope::pipeline::{Pipeline, PipelineOptions};
use tendonscope::source::recording::{read_pair, Recording};
use tendonscope::vision::Rig;

fn bench(c: &mut Criterion) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/paper-grid");
    let rec = Recording::open(dir).expect("fixture");
    let rig = Rig::load(format!("{dir}/rig.yaml")).expect("rig");
    let robot = Robot::from_file(format!("{dir}/robot.yaml")).expect("robot");
    let pipe =
        Pipeline::new(rig, LoadModel::new(robot), PipelineOptions::default()).expect("pipeline");
    let frames: Vec<_> = rec
        .frames
        .iter()
        .filter_map(|f| read_pair(f).ok())
        .collect();
    let mut g = c.benchmark_group("pipeline");
    g.throughput(Throughput::Elements(1));
    g.sample_size(20);
    let mut i = 0;
    g.bench_function("stereo_pair_640x480", |b| {
        b.iter(|| {
            let f = &frames[i % frames.len()];
            i += 1;
            pipe.process(f.left.view(), f.right.view())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
