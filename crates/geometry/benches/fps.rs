//! Farthest point sampling: 2048 samples from 2048, 16 384 and 10⁶ points.
//!
//! The inputs (points on a noisy torus-and-plate surface, like a scan) are also written to
//! `target/bench-inputs/fps_<N>.f32` so `benches/python/fps_ref.py` times fpsample on the same data.

use aranet_geometry::cloud::fps::farthest_point_sample;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;

mod inputs;

fn bench_fps(c: &mut Criterion) {
    let mut group = c.benchmark_group("fps_2048");
    group.sample_size(10);
    for n in [2048usize, 16_384, 1_000_000] {
        let pts = inputs::scan_like(n, 42);
        inputs::save(&format!("fps_{n}"), &pts);
        group.bench_with_input(BenchmarkId::from_parameter(n), &pts, |b, pts| {
            b.iter(|| farthest_point_sample(black_box(pts), 2048, 0).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench_fps);
criterion_main!(benches);
