//! Seeded initialisation is reproducible. Alone in its own test binary: Burn's CPU RNG is
//! process-wide, so unseeded initialisations in parallel tests would share it.

use aranet_models::{GeneratorConfig, Inventory, OutputMode, init_seeded};
use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};

/// All float tensors of a module, flattened in visiting order.
struct Values(Vec<f32>);

impl ModuleVisitor for Values {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0
            .extend(param.val().into_data().try_to_vec::<f32>().unwrap());
    }
}

fn weights(module: &impl Module) -> Vec<f32> {
    let mut v = Values(Vec::new());
    module.visit(&mut v);
    v.0
}

#[test]
fn same_seed_same_weights() {
    let device = Device::flex();
    let config = GeneratorConfig::aranet_compact(OutputMode::MissingRegion);
    let a = init_seeded(&device, 42, |d| config.init(d)).unwrap();
    let b = init_seeded(&device, 42, |d| config.init(d)).unwrap();
    let c = init_seeded(&device, 43, |d| config.init(d)).unwrap();
    let (wa, wb, wc) = (weights(&a), weights(&b), weights(&c));
    assert_eq!(
        wa.len(),
        Inventory::of(&a)
            .tensors
            .iter()
            .map(|t| t.count)
            .sum::<usize>()
    );
    assert_eq!(wa, wb);
    assert_ne!(wa, wc);
}
