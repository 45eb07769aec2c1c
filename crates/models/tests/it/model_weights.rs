//! Weight files round-trip: a saved module loads into a freshly initialised one and then
//! computes exactly the same outputs; a file for another architecture is rejected.

use aranet_core::{Completer, MultiScaleCloud};
use aranet_models::{GeneratorCompleter, GeneratorConfig, OutputMode, load_weights, save_weights};
use burn::module::RunningState;
use burn::tensor::{Device, Tensor, TensorData};

fn config() -> GeneratorConfig {
    GeneratorConfig {
        point_scales: vec![64, 32, 16],
        encoder_channels: vec![8, 8, 16, 16, 32, 32],
        trunk_channels: vec![64, 32, 32],
        medium_channels: 8,
        fine_channels: vec![16, 8],
        refinement_channels: Some(vec![8, 16]),
        ..GeneratorConfig::aranet_compact(OutputMode::MissingRegion)
    }
}

fn input() -> MultiScaleCloud {
    let cloud = |n: usize| -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| {
                let t = i as f32 * 0.37;
                [t.sin(), t.cos(), (t * 0.5).sin()]
            })
            .collect()
    };
    MultiScaleCloud {
        scales: vec![cloud(64), cloud(32), cloud(16)],
    }
}

#[test]
fn burnpack_round_trip() {
    let device = Device::flex();
    let config = config();
    let mut trained = config.init(&device).unwrap();
    // A non-default running statistic must survive the round trip too.
    trained.latentfeature.bn1.running_var = RunningState::new(Tensor::from_data(
        TensorData::new(vec![2.5f32], [1]),
        &device,
    ));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("aranet.bpk");
    save_weights(&trained, &path).unwrap();

    let loaded = load_weights(config.init(&device).unwrap(), &path).unwrap();
    let run = |g| GeneratorCompleter::new(g, &config, None, device.clone()).complete(&[input()]);
    let fresh = run(config.init(&device).unwrap()).unwrap();
    let expected = run(trained).unwrap();
    assert_eq!(run(loaded).unwrap(), expected);
    assert_ne!(fresh, expected);

    let other = GeneratorConfig::aranet_compact(OutputMode::Complete);
    assert!(load_weights(other.init(&device).unwrap(), &path).is_err());
    assert!(
        load_weights(
            config.init(&device).unwrap(),
            &dir.path().join("missing.bpk")
        )
        .is_err()
    );
}
