//! Parameter counts of every architecture, checked against the PyTorch originals and against
//! the documented ARaNet-full breakdown (docs/models.md).

use aranet_core::Arch;
use aranet_models::{
    ArchModules, DiscriminatorConfig, GeneratorConfig, Inventory, OutputMode, TensorKind,
};
use burn::tensor::Device;

fn total(arch: Arch) -> usize {
    arch.inventory(&Device::flex()).unwrap().total_params()
}

#[test]
fn published_totals() {
    assert_eq!(total(Arch::PfNet), 76_567_576);
    assert_eq!(total(Arch::PfNetDiscriminator), 197_505);
    assert_eq!(total(Arch::Pcn), 6_861_059);
}

/// Channel attention C → C/r → C with biases: C²·2/r + C/r + C parameters.
fn attention(c: usize, r: usize) -> usize {
    2 * c * (c / r) + c / r + c
}

#[test]
fn aranet_full_breakdown() {
    let inv = Arch::AranetFull.inventory(&Device::flex()).unwrap();
    let attention_total = 3 * [128, 256, 512, 1024]
        .into_iter()
        .map(|c| attention(c, 2))
        .sum::<usize>();
    assert_eq!(attention_total, 4_186_560);
    let attention_measured: usize = inv
        .tensors
        .iter()
        .filter(|t| t.kind == TensorKind::Parameter && t.path.contains(".ca"))
        .map(|t| t.count)
        .sum();
    assert_eq!(attention_measured, attention_total);

    // BN after fc1..fc3 (1024, 512, 256) and conv1_1, conv1_2 (512, 256): 2 per channel.
    let decoder_bn: usize = ["bn1.", "bn2.", "bn3.", "bn1_.", "bn2_."]
        .iter()
        .map(|p| inv.params_under(p))
        .sum();
    assert_eq!(decoder_bn, 2 * (1024 + 512 + 256) + 2 * (512 + 256));
    assert_eq!(decoder_bn, 5_120);

    // Transposed conv 3→64 (256), BN 64 (128), 1×1 64→128 (8,320), BN 128 (256), 1×1 128→3 (387).
    assert_eq!(inv.params_under("refine."), 256 + 128 + 8_320 + 256 + 387);
    assert_eq!(inv.params_under("refine."), 9_347);

    // Scale fusion is PF-Net's own Conv1d(3, 1, 1) + BN(1): nothing added.
    assert_eq!(inv.params_under("latentfeature.conv1."), 4);
    assert_eq!(inv.params_under("latentfeature.bn1."), 2);

    assert_eq!(inv.total_params(), 76_567_576 + 4_186_560 + 5_120 + 9_347);
    assert_eq!(inv.total_params(), 80_768_603);
    // Table 4 of the paper: 308.15 (MiB of f32 weights); PF-Net 292.07.
    let mib = inv.total_params() as f64 * 4.0 / (1024.0 * 1024.0);
    assert!((mib - 308.15).abs() < 0.1, "ARaNet-full is {mib:.2} MiB");
}

#[test]
fn aranet_compact_is_the_same_topology_narrower() {
    let device = Device::flex();
    let full = Arch::AranetFull.inventory(&device).unwrap();
    let compact = Arch::AranetCompact.inventory(&device).unwrap();
    let layers = |inv: &Inventory| -> Vec<String> {
        inv.per_layer().into_iter().map(|(name, _)| name).collect()
    };
    assert_eq!(layers(&full), layers(&compact));
    assert_eq!(compact.total_params(), 11_753_051);
    assert!(compact.total_params() * 6 < full.total_params());
}

#[test]
fn parameter_names_follow_pytorch() {
    let inv = Arch::PfNet.inventory(&Device::flex()).unwrap();
    let shape = |path: &str| {
        inv.tensors
            .iter()
            .find(|t| t.path == path)
            .map(|t| t.shape.clone())
            .unwrap_or_else(|| panic!("no tensor {path}"))
    };
    assert_eq!(
        shape("latentfeature.Convlayers1.0.conv1.weight"),
        [64, 1, 1, 3]
    );
    assert_eq!(
        shape("latentfeature.Convlayers3.0.conv6.weight"),
        [1024, 512, 1, 1]
    );
    assert_eq!(shape("latentfeature.Convlayers2.0.bn6.gamma"), [1024]);
    assert_eq!(shape("latentfeature.Convlayers2.0.bn6.running_var"), [1024]);
    assert_eq!(shape("latentfeature.conv1.weight"), [1, 3, 1]);
    assert_eq!(shape("fc1_1.weight"), [1024, 65536]);
    assert_eq!(shape("conv1_3.weight"), [12, 256, 1]);
    assert_eq!(shape("conv2_1.bias"), [6]);
    assert_eq!(inv.tensors.len(), 3 * 6 * 4 + 3 * 6 * 2 + 4 + 2 + 10 * 2);
    // 19 BatchNorms × (running_mean + running_var) are buffers, not parameters.
    assert_eq!(
        inv.total_buffers(),
        2 * (3 * (64 + 64 + 128 + 256 + 512 + 1024) + 1)
    );
    assert!(!inv.tensors.iter().any(|t| t.path.contains(".ca")));

    let d = Inventory::of(&DiscriminatorConfig::new().init(&Device::flex()).unwrap());
    assert_eq!(d.per_layer().len(), 15);
    assert!(d.tensors.iter().any(|t| t.path == "bn_3.beta"));
    assert!(
        d.tensors
            .iter()
            .any(|t| t.path == "fc1.weight" && t.shape == [448, 256])
    );

    let pcn = Arch::Pcn.inventory(&Device::flex()).unwrap();
    assert!(
        pcn.tensors
            .iter()
            .any(|t| t.path == "final_conv.0.weight" && t.shape == [512, 1029, 1])
    );
    assert!(
        pcn.tensors
            .iter()
            .any(|t| t.path == "mlp.2.weight" && t.shape == [1024, 3072])
    );
}

#[test]
fn complete_mode_widens_only_the_last_fine_conv() {
    let device = Device::flex();
    let missing = Inventory::of(
        &GeneratorConfig::pfnet(OutputMode::MissingRegion)
            .init(&device)
            .unwrap(),
    );
    let complete = Inventory::of(
        &GeneratorConfig::pfnet(OutputMode::Complete)
            .init(&device)
            .unwrap(),
    );
    // conv1_3: 256 → 12 becomes 256 → 48.
    assert_eq!(
        complete.total_params() - missing.total_params(),
        (48 - 12) * 256 + (48 - 12)
    );
}

#[test]
fn arch_names_round_trip() {
    for arch in Arch::ALL {
        assert_eq!(arch.name().parse::<Arch>().unwrap(), arch);
    }
    assert!("pf-net".parse::<Arch>().is_err());
}

#[test]
fn invalid_configs_are_rejected() {
    let device = Device::flex();
    let mut config = GeneratorConfig::aranet_full(OutputMode::MissingRegion);
    config.fine_points = 500;
    assert!(config.init(&device).is_err());
    let mut config = GeneratorConfig::pfnet(OutputMode::MissingRegion);
    config.point_scales = vec![2048, 1024];
    assert!(config.init(&device).is_err());
    let mut config = GeneratorConfig::pfnet(OutputMode::MissingRegion);
    config.attention_reduction = Some(0);
    assert!(config.init(&device).is_err());
}
