//! Forward passes of every architecture: output shapes of each decoder level, inference-mode
//! batch norm, input validation, and sharing one model across threads.

use std::sync::Arc;

use aranet_core::{Completer, InferenceError, MultiScaleCloud};
use aranet_geometry::cloud::Point;
use aranet_models::{
    DiscriminatorConfig, GeneratorCompleter, GeneratorConfig, OutputMode, PcnCompleter, PcnConfig,
    init_seeded,
};
use burn::module::RunningState;
use burn::tensor::{Device, Tensor, TensorData};

/// A deterministic pseudo-random point set on the unit sphere's scale.
fn points(n: usize, salt: u32) -> Vec<Point> {
    (0..n as u32)
        .map(|i| {
            let h = |k: u32| {
                let v = (i.wrapping_mul(2_654_435_761) ^ (k + salt).wrapping_mul(40_503)) % 20_001;
                v as f32 / 10_000.0 - 1.0
            };
            [h(1), h(2), h(3)]
        })
        .collect()
}

fn pyramid(scales: &[usize], salt: u32) -> MultiScaleCloud {
    MultiScaleCloud {
        scales: scales.iter().map(|&n| points(n, salt)).collect(),
    }
}

/// A small ARaNet (or PF-Net with `aranet = false`) with the real point counts per level.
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

fn sizes(clouds: &[Vec<Point>]) -> Vec<usize> {
    clouds.iter().map(Vec::len).collect()
}

#[test]
fn small_generators_expose_every_level() {
    let device = Device::flex();
    for aranet in [false, true] {
        for mode in [OutputMode::MissingRegion, OutputMode::Complete] {
            let config = small(aranet, mode);
            let model = GeneratorCompleter::new(
                config.init(&device).unwrap(),
                &config,
                None,
                device.clone(),
            );
            let batch = [
                pyramid(&config.point_scales, 1),
                pyramid(&config.point_scales, 2),
            ];
            let out = model.complete(&batch).unwrap();
            assert_eq!(sizes(&out.coarse), [64, 64]);
            assert_eq!(sizes(out.medium.as_ref().unwrap()), [128, 128]);
            assert_eq!(sizes(&out.fine), vec![mode.fine_points(); 2]);
            assert_eq!(
                out.refined.as_ref().map(|r| sizes(r)),
                aranet.then(|| vec![192, 192])
            );
            assert!(out.plausibility.is_none());
            assert!(out.fine.iter().flatten().flatten().all(|c| c.is_finite()));
        }
    }
}

#[test]
fn medium_and_fine_points_grow_around_their_parents() {
    // PF-Net: medium point 2i, 2i+1 are offsets of coarse point i; with zero offsets they
    // coincide. Checked structurally: zeroing conv2_1 makes each medium pair equal its parent.
    let device = Device::flex();
    let config = small(false, OutputMode::MissingRegion);
    let mut g = config.init(&device).unwrap();
    let w = g.conv2_1.weight.val().zeros_like();
    g.conv2_1.weight = burn::module::Param::from_tensor(w);
    g.conv2_1.bias = g
        .conv2_1
        .bias
        .map(|b| burn::module::Param::from_tensor(b.val().zeros_like()));
    let model = GeneratorCompleter::new(g, &config, None, device);
    let out = model.complete(&[pyramid(&config.point_scales, 3)]).unwrap();
    let medium = &out.medium.unwrap()[0];
    for (i, c) in out.coarse[0].iter().enumerate() {
        assert_eq!(&medium[2 * i], c);
        assert_eq!(&medium[2 * i + 1], c);
    }
}

#[test]
fn full_size_aranet_with_discriminator() {
    let device = Device::flex();
    let config = GeneratorConfig::aranet_full(OutputMode::MissingRegion);
    let generator = config.init(&device).unwrap();
    let discriminator = DiscriminatorConfig::new().init(&device).unwrap();
    let model = GeneratorCompleter::new(generator, &config, Some(discriminator), device);
    assert_eq!(model.input_scales(), [2048, 1024, 512]);
    let out = model.complete(&[pyramid(&[2048, 1024, 512], 4)]).unwrap();
    assert_eq!(sizes(&out.coarse), [64]);
    assert_eq!(sizes(out.medium.as_ref().unwrap()), [128]);
    assert_eq!(sizes(out.refined.as_ref().unwrap()), [192]);
    assert_eq!(sizes(&out.fine), [512]);
    let p = out.plausibility.unwrap();
    assert_eq!(p.len(), 1);
    assert!((0.0..=1.0).contains(&p[0]));
}

#[test]
fn pcn_levels() {
    let device = Device::flex();
    let config = PcnConfig::new()
        .with_first_channels(vec![16, 32])
        .with_second_channels(vec![32, 64])
        .with_mlp_channels(vec![64])
        .with_folding_channels(vec![32])
        .with_num_coarse(32);
    let model = PcnCompleter::new(config.init(&device).unwrap(), 100, device);
    let out = model
        .complete(&[pyramid(&[100], 5), pyramid(&[100], 6)])
        .unwrap();
    assert_eq!(sizes(&out.coarse), [32, 32]);
    assert_eq!(sizes(&out.fine), [512, 512]);
    assert!(out.medium.is_none() && out.refined.is_none());
}

#[test]
fn batch_norm_uses_running_statistics_in_inference() {
    let device = Device::flex();
    let config = small(true, OutputMode::MissingRegion);
    let g = init_seeded(&device, 7, |d| config.init(d)).unwrap();
    let (a, b) = (
        pyramid(&config.point_scales, 8),
        pyramid(&config.point_scales, 9),
    );

    // With running statistics, an item's output does not depend on the rest of its batch.
    let model = GeneratorCompleter::new(g.clone(), &config, None, device.clone());
    let alone = model.complete(std::slice::from_ref(&a)).unwrap();
    let together = model.complete(&[a.clone(), b]).unwrap();
    for (x, y) in alone.fine[0]
        .iter()
        .flatten()
        .zip(together.fine[0].iter().flatten())
    {
        assert!((x - y).abs() < 1e-5, "{x} vs {y}");
    }
    // Same input, same output.
    assert_eq!(model.complete(std::slice::from_ref(&a)).unwrap(), alone);

    // Setting the fused latent's running mean changes the output, deterministically.
    let with_mean = |mean: f32| {
        let mut g = g.clone();
        g.latentfeature.bn1.running_mean =
            RunningState::new(Tensor::from_data(TensorData::new(vec![mean], [1]), &device));
        let model = GeneratorCompleter::new(g, &config, None, device.clone());
        model.complete(std::slice::from_ref(&a)).unwrap()
    };
    let shifted = with_mean(-3.0);
    assert_ne!(shifted.fine, alone.fine);
    assert_eq!(with_mean(-3.0), shifted);
    assert_eq!(with_mean(0.0), alone);
}

#[test]
fn bad_batches_are_errors() {
    let device = Device::flex();
    let config = small(false, OutputMode::MissingRegion);
    let model = GeneratorCompleter::new(config.init(&device).unwrap(), &config, None, device);
    assert_eq!(model.complete(&[]), Err(InferenceError::EmptyBatch));
    let short = MultiScaleCloud {
        scales: vec![points(96, 1)],
    };
    assert!(matches!(
        model.complete(&[short]),
        Err(InferenceError::ScaleCount { item: 0, .. })
    ));
    let wrong = pyramid(&[96, 47, 24], 1);
    assert!(matches!(
        model.complete(&[pyramid(&config.point_scales, 1), wrong]),
        Err(InferenceError::ScaleSize {
            item: 1,
            scale: 1,
            expected: 48,
            got: 47
        })
    ));
    let mut nan = pyramid(&config.point_scales, 1);
    nan.scales[2][5][1] = f32::NAN;
    assert_eq!(
        model.complete(&[nan]),
        Err(InferenceError::NonFinite { item: 0 })
    );
}

#[test]
fn one_model_serves_several_threads() {
    let device = Device::flex();
    let config = small(true, OutputMode::Complete);
    let model: Arc<dyn Completer> = Arc::new(GeneratorCompleter::new(
        config.init(&device).unwrap(),
        &config,
        None,
        device,
    ));
    let input = pyramid(&config.point_scales, 10);
    let expected = model.complete(std::slice::from_ref(&input)).unwrap();
    let handles: Vec<_> = (0..2)
        .map(|_| {
            let (model, input) = (Arc::clone(&model), input.clone());
            std::thread::spawn(move || model.complete(&[input]).unwrap())
        })
        .collect();
    for h in handles {
        assert_eq!(h.join().unwrap(), expected);
    }
}

#[test]
#[allow(deprecated)] // `Device::ndarray()` is deprecated in Burn 0.22; we keep it selectable.
fn flex_and_ndarray_agree() {
    use burn::module::Module;
    let flex = Device::flex();
    let config = small(true, OutputMode::MissingRegion);
    let g = config.init(&flex).unwrap();
    let on_ndarray = g.clone().to_device(&Device::ndarray());
    let input = [pyramid(&config.point_scales, 11)];
    let a = GeneratorCompleter::new(g, &config, None, flex)
        .complete(&input)
        .unwrap();
    let b = GeneratorCompleter::new(on_ndarray, &config, None, Device::ndarray())
        .complete(&input)
        .unwrap();
    for (x, y) in a.fine[0].iter().flatten().zip(b.fine[0].iter().flatten()) {
        assert!((x - y).abs() < 1e-4, "flex {x} vs ndarray {y}");
    }
}
