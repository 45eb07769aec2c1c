//! Criterion benchmarks of the completion networks' forward (seeded weights, batch 1 unless
//! named): the fused inference form on flex for every architecture, the module form of
//! ARaNet-full beside it, and ARaNet-compact on ndarray. `aranet bench` covers the full grid
//! (batches, backends, workers, memory); `benches/models.sh` runs it with the PyTorch and ONNX
//! Runtime references and writes BENCHMARKS.md's table.

use std::hint::black_box;

use aranet_core::{Arch, Backend};
use aranet_models::{BackendDevice, LayerForm, SeededModel};
use criterion::{Criterion, criterion_group, criterion_main};

fn forward(c: &mut Criterion) {
    let mut group = c.benchmark_group("forward");
    group.sample_size(10);
    let cases = [
        (Arch::AranetFull, Backend::Flex, LayerForm::Fused, 1),
        (Arch::AranetFull, Backend::Flex, LayerForm::Module, 1),
        (Arch::AranetFull, Backend::Flex, LayerForm::Fused, 4),
        (Arch::PfNet, Backend::Flex, LayerForm::Fused, 1),
        (Arch::AranetCompact, Backend::Flex, LayerForm::Fused, 1),
        (Arch::AranetCompact, Backend::Ndarray, LayerForm::Fused, 1),
        (Arch::Pcn, Backend::Flex, LayerForm::Fused, 1),
    ];
    for (arch, backend, form, batch) in cases {
        let model = SeededModel::new(arch, backend, form, 0).expect("seeded model");
        let inputs = model.inputs(batch, 1, &backend.device());
        group.bench_function(format!("{arch}/{backend}/{form}/b{batch}"), |b| {
            b.iter(|| black_box(model.run(black_box(&inputs)).expect("forward")))
        });
    }
    group.finish();
}

criterion_group!(benches, forward);
criterion_main!(benches);
