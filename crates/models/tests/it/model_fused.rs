//! The fused inference form (1×1 convolutions as matmuls, BatchNorm folded in, the attention
//! and PCN rewrites of `src/model/fused.rs`) computes the same function as the module form:
//! every level within 1e-5, on both backends, with BatchNorm statistics far from the identity.

use aranet_core::Backend;
use aranet_models::{
    BackendDevice, DiscriminatorConfig, FusedDiscriminator, GeneratorCompleter, GeneratorConfig,
    LayerForm, OutputMode, PcnCompleter, PcnConfig, init_seeded,
};
use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Tensor, TensorData};

/// Replaces every BatchNorm tensor (γ, β, running mean and variance) by values in [0.5, 1.5],
/// so folding has something to fold.
struct PerturbBatchNorm {
    depth: usize,
    drawn: u64,
}

impl ModuleMapper for PerturbBatchNorm {
    fn enter_module(&mut self, _name: &str, container_type: &str) {
        if container_type == "Struct:BatchNorm" || self.depth > 0 {
            self.depth += 1;
        }
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.depth = self.depth.saturating_sub(1);
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if self.depth == 0 {
            return param;
        }
        param.map(|t| {
            let shape = t.shape();
            let n = shape.num_elements();
            let values: Vec<f32> = (0..n as u64)
                .map(|i| {
                    self.drawn += 1;
                    let h = (self.drawn.wrapping_add(i)).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 40;
                    0.5 + (h % 10_007) as f32 / 10_007.0
                })
                .collect();
            Tensor::from_data(TensorData::new(values, shape), &t.device())
        })
    }
}

fn perturb<M: Module>(m: M) -> M {
    m.map(&mut PerturbBatchNorm { depth: 0, drawn: 0 })
}

/// `(B, n, 3)` points in the unit ball, deterministic.
fn cloud(b: usize, n: usize, salt: u32, device: &Device) -> Tensor<3> {
    let values: Vec<f32> = (0..(b * n * 3) as u32)
        .map(|i| {
            let v = (i.wrapping_mul(2_654_435_761) ^ salt.wrapping_mul(40_503)) % 20_001;
            v as f32 / 20_000.0 - 0.5
        })
        .collect();
    Tensor::from_data(TensorData::new(values, [b, n, 3]), device)
}

fn max_abs_diff(a: Tensor<3>, b: Tensor<3>) -> (f32, f32) {
    let a = a.into_data().try_to_vec::<f32>().unwrap();
    let b = b.into_data().try_to_vec::<f32>().unwrap();
    assert_eq!(a.len(), b.len());
    let diff = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max);
    let scale = b.iter().map(|y| y.abs()).fold(0.0, f32::max);
    (diff, scale)
}

const TOLERANCE: f32 = 1e-5;

/// A small ARaNet / PF-Net with every component (attention, decoder BN, refinement).
fn small(aranet: bool, mode: OutputMode) -> GeneratorConfig {
    let base = if aranet {
        GeneratorConfig::aranet_compact(mode)
    } else {
        GeneratorConfig::pfnet(mode)
    };
    GeneratorConfig {
        point_scales: vec![96, 48, 24],
        encoder_channels: vec![8, 8, 16, 16, 32, 32],
        trunk_channels: vec![64, 32, 32],
        medium_channels: 8,
        fine_channels: vec![16, 8],
        refinement_channels: aranet.then(|| vec![8, 16]),
        ..base
    }
}

fn check_generator(name: &str, config: &GeneratorConfig, backend: Backend) {
    let device = backend.device();
    let g = perturb(init_seeded(&device, 5, |d| config.init(d)).unwrap());
    let form = |f| GeneratorCompleter::with_form(g.clone(), config, None, device.clone(), f);
    let (module, fused) = (
        form(LayerForm::Module).unwrap(),
        form(LayerForm::Fused).unwrap(),
    );
    assert_eq!(fused.form(), LayerForm::Fused);
    let s = &config.point_scales;
    let scales = || [0, 1, 2].map(|i| cloud(2, s[i], i as u32 + 1, &device));
    let (a, b) = (
        fused.forward(scales()).unwrap(),
        module.forward(scales()).unwrap(),
    );
    let mut levels = vec![
        ("coarse", a.coarse, b.coarse),
        ("medium", a.medium, b.medium),
        ("fine", a.fine, b.fine),
    ];
    if let (Some(x), Some(y)) = (a.refined, b.refined) {
        levels.push(("refined", x, y));
    }
    for (level, x, y) in levels {
        let (diff, scale) = max_abs_diff(x, y);
        eprintln!("{name} {backend} {level}: fused vs module {diff:.2e} (|x| ≤ {scale:.2})");
        assert!(
            diff <= TOLERANCE,
            "{name} on {backend}: {level} fused differs from module by {diff}"
        );
    }
}

#[test]
fn fused_small_generators_equal_the_module_form_on_both_backends() {
    for backend in Backend::ALL {
        for aranet in [false, true] {
            for mode in [OutputMode::MissingRegion, OutputMode::Complete] {
                let name = format!("small aranet={aranet} {mode:?}");
                check_generator(&name, &small(aranet, mode), backend);
            }
        }
    }
}

#[test]
fn fused_full_size_generators_equal_the_module_form() {
    for (name, config) in [
        ("pfnet", GeneratorConfig::pfnet(OutputMode::MissingRegion)),
        (
            "aranet-compact",
            GeneratorConfig::aranet_compact(OutputMode::MissingRegion),
        ),
        (
            "aranet-full",
            GeneratorConfig::aranet_full(OutputMode::MissingRegion),
        ),
    ] {
        check_generator(name, &config, Backend::Flex);
    }
}

#[test]
fn fused_pcn_equals_the_module_form() {
    let small = PcnConfig {
        first_channels: vec![8, 16],
        second_channels: vec![32, 24],
        mlp_channels: vec![32, 32],
        folding_channels: vec![16, 16],
        num_coarse: 20,
        ..PcnConfig::new()
    };
    for (name, config, backend, points) in [
        ("small", small.clone(), Backend::Flex, 64),
        ("small", small, Backend::Ndarray, 64),
        ("full", PcnConfig::new(), Backend::Flex, 2048),
    ] {
        let device = backend.device();
        let p = init_seeded(&device, 9, |d| config.init(d)).unwrap();
        let form = |f| PcnCompleter::with_form(p.clone(), points, device.clone(), f).unwrap();
        let (a, b) = (
            form(LayerForm::Fused)
                .forward(cloud(2, points, 3, &device))
                .unwrap(),
            form(LayerForm::Module)
                .forward(cloud(2, points, 3, &device))
                .unwrap(),
        );
        for (level, x, y) in [("coarse", a.coarse, b.coarse), ("fine", a.fine, b.fine)] {
            let (diff, scale) = max_abs_diff(x, y);
            eprintln!(
                "pcn {name} {backend} {level}: fused vs module {diff:.2e} (|x| ≤ {scale:.2})"
            );
            assert!(diff <= TOLERANCE, "pcn {name} {backend} {level}: {diff}");
        }
    }
}

#[test]
fn fused_discriminator_equals_the_module_form() {
    for backend in Backend::ALL {
        let device = backend.device();
        let d = perturb(init_seeded(&device, 4, |d| DiscriminatorConfig::new().init(d)).unwrap())
            .valid();
        let fused = FusedDiscriminator::new(&d).unwrap();
        let x = cloud(3, 512, 7, &device);
        let (a, b) = (fused.forward(x.clone()).unwrap(), d.forward(x));
        let (diff, _) = max_abs_diff(a.unsqueeze_dim(2), b.unsqueeze_dim(2));
        assert!(diff <= TOLERANCE, "discriminator on {backend}: {diff}");
    }
}

#[test]
fn backend_and_form_names_parse() {
    assert_eq!("flex".parse::<Backend>().unwrap(), Backend::Flex);
    assert_eq!("ndarray".parse::<Backend>().unwrap(), Backend::Ndarray);
    assert!(
        "cuda"
            .parse::<Backend>()
            .unwrap_err()
            .to_string()
            .contains("flex, ndarray")
    );
    assert_eq!("fused".parse::<LayerForm>().unwrap(), LayerForm::Fused);
    assert_eq!(LayerForm::default(), LayerForm::Fused);
    assert_eq!(Backend::default(), Backend::Flex);
}

#[test]
fn bf16_generators_stay_near_f32_and_fall_back_to_it_exactly() {
    use aranet_models::{FusedGenerator, Kernel, Precision};

    for (name, config) in [
        ("small aranet", small(true, OutputMode::MissingRegion)),
        (
            "aranet-compact",
            GeneratorConfig::aranet_compact(OutputMode::MissingRegion),
        ),
    ] {
        let device = Backend::Flex.device();
        let g = perturb(init_seeded(&device, 5, |d| config.init(d)).unwrap()).valid();
        let f32_form = FusedGenerator::new(&g).unwrap();
        let s = &config.point_scales;
        let scales = || [0, 1, 2].map(|i| cloud(2, s[i], i as u32 + 1, &device));
        let want = f32_form.forward(scales()).unwrap();
        // Without the CPU features the chain ends at f32: the same function, bit for bit.
        let fallback = f32_form
            .clone()
            .with_precision(Precision::Bf16, Kernel::F32);
        assert_eq!(fallback.precision(), Precision::F32);
        let (diff, _) = max_abs_diff(fallback.forward(scales()).unwrap().fine, want.fine.clone());
        assert_eq!(diff, 0.0, "{name}: the f32 fallback differs");
        if Kernel::detect() != Kernel::Avx512Bf16 {
            eprintln!("{name}: no AVX512-BF16 on this CPU, the bf16 kernel is not run");
            continue;
        }
        let bf16 = f32_form.with_precision(Precision::Bf16, Kernel::Avx512Bf16);
        assert_eq!(bf16.precision(), Precision::Bf16);
        let got = bf16.forward(scales()).unwrap();
        for (level, x, y) in [
            ("coarse", got.coarse, want.coarse.clone()),
            ("fine", got.fine, want.fine.clone()),
        ] {
            let (diff, scale) = max_abs_diff(x, y);
            eprintln!("{name} {level}: bf16 vs f32 {diff:.2e} (|x| ≤ {scale:.2})");
            assert!(
                diff > 0.0,
                "{name} {level}: bf16 equals f32: not run in bf16"
            );
            assert!(
                diff <= 0.02 * scale,
                "{name} {level}: bf16 differs from f32 by {diff} (|x| ≤ {scale})"
            );
        }
    }
}
