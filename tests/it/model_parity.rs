//! PyTorch parity: `tests/python/model_reference.py` (our PyTorch re-implementation of each
//! network) saves seeded weights with non-trivial BatchNorm statistics, inputs and every output
//! level; the weights are imported into the Burn modules from the `.pt` and the
//! `.safetensors` file (which must give identical tensors) on the flex and the ndarray
//! backend, and every level of the forward must match within 1e-4, in the module form and in the fused
//! inference form (BatchNorm folded, 1×1 convolutions as matmuls). Also: the importer's errors name the tensor, checkpoint wrappers are removed, and
//! `aranet import` writes a model directory that loads by path.
//!
//! Needs the PyTorch venv (tests/run.sh makes it with tests/python/torch-venv.sh); without it
//! the tests fail rather than skip.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use aranet_core::{Arch, MultiScaleCloud};
use aranet_models::package::ModelPackage;
use aranet_models::{
    ArchModules, FusedGenerator, FusedPcn, GeneratorOutput, ImportError, OutputMode, PcnConfig,
    PcnOutput, WeightFormat, import_weights,
};
use burn::module::Module;
use burn::store::ModuleSnapshot;
use burn::tensor::{Device, Tensor, TensorData};
use serde_json::Value;

/// The bound every level must meet.
const TOLERANCE: f32 = 1e-4;

/// A reference run of model_reference.py: its directory and `reference.json`.
struct Reference {
    dir: tempfile::TempDir,
    meta: Value,
}

impl Reference {
    /// Runs model_reference.py for `arch` with extra `flags` (`--variants`, `--grads`).
    fn generate(arch: Arch, flags: &[&str]) -> Self {
        let dir = tempfile::tempdir().expect("tempdir");
        let started = Instant::now();
        let mut cmd = crate::common::torch_python();
        cmd.arg(crate::common::python_script("model_reference.py"))
            .arg(arch.name())
            .arg(dir.path());
        cmd.args(flags);
        let out = cmd.output().expect("spawn the PyTorch python");
        assert!(
            out.status.success(),
            "model_reference.py {arch} failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        eprintln!(
            "{arch}: PyTorch reference in {:.1} s",
            started.elapsed().as_secs_f64()
        );
        let meta = serde_json::from_slice(
            &std::fs::read(dir.path().join("reference.json")).expect("reference.json"),
        )
        .expect("reference.json is JSON");
        Self { dir, meta }
    }

    fn path(&self, file: &Value) -> PathBuf {
        self.dir.path().join(file.as_str().expect("file name"))
    }

    fn weights(&self, format: &str) -> PathBuf {
        self.path(&self.meta["weights"][format])
    }

    /// A `{file, shape}` entry's values and shape.
    fn array(&self, entry: &Value) -> (Vec<f32>, Vec<usize>) {
        let bytes = std::fs::read(self.path(&entry["file"])).expect("fixture file");
        let values: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let shape: Vec<usize> = entry["shape"]
            .as_array()
            .expect("shape")
            .iter()
            .map(|d| d.as_u64().expect("dimension") as usize)
            .collect();
        assert_eq!(values.len(), shape.iter().product::<usize>());
        (values, shape)
    }

    /// A `{file, shape}` entry of rank 3 as a tensor on `device`.
    fn tensor3(&self, entry: &Value, device: &Device) -> Tensor<3> {
        let (values, shape) = self.array(entry);
        Tensor::from_data(
            TensorData::new(values, [shape[0], shape[1], shape[2]]),
            device,
        )
    }

    fn inputs(&self, device: &Device) -> Vec<Tensor<3>> {
        self.meta["inputs"]
            .as_array()
            .expect("inputs")
            .iter()
            .map(|entry| self.tensor3(entry, device))
            .collect()
    }

    /// Max |Burn − PyTorch| per output level, failing on a shape or level mismatch.
    fn diffs(&self, levels: Vec<(&'static str, Tensor<3>)>) -> Vec<(&'static str, f32)> {
        let outputs = self.meta["outputs"].as_object().expect("outputs");
        assert_eq!(outputs.len(), levels.len(), "levels: {:?}", outputs.keys());
        levels
            .into_iter()
            .map(|(level, tensor)| {
                let (expected, shape) = self.array(&outputs[level]);
                assert_eq!(tensor.dims().to_vec(), shape, "{level} shape");
                let got = tensor.into_data().try_to_vec::<f32>().expect("f32 output");
                let diff = got
                    .iter()
                    .zip(&expected)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0f32, f32::max);
                assert!(diff.is_finite(), "{level}: non-finite output");
                (level, diff)
            })
            .collect()
    }
}

#[allow(deprecated)] // `Device::ndarray()` is deprecated in Burn 0.22; we still ship it.
fn backends() -> [(&'static str, Device); 2] {
    [("flex", Device::flex()), ("ndarray", Device::ndarray())]
}

/// Imports the reference's `.pt` and `.safetensors` into fresh modules, checks that both
/// files give the very same tensors, and returns the first.
fn import_both<M: Module>(reference: &Reference, arch: Arch, build: impl Fn() -> M) -> M {
    let (from_pt, pt) = import_weights(build(), &reference.weights("pytorch"), arch).unwrap();
    let (from_st, st) = import_weights(build(), &reference.weights("safetensors"), arch).unwrap();
    assert_eq!(
        (pt.format, st.format),
        (WeightFormat::Pytorch, WeightFormat::Safetensors)
    );
    assert_eq!(pt.applied, st.applied);
    // Every BatchNorm's num_batches_tracked is in the state dict and is left out.
    let bn_layers = from_pt
        .collect(None, None, false)
        .iter()
        .filter(|t| t.name.ends_with(".running_var"))
        .count();
    assert_eq!(pt.skipped_counters, bn_layers);
    assert_eq!(st.skipped_counters, bn_layers);
    let (a, b) = (
        from_pt.collect(None, None, false),
        from_st.collect(None, None, false),
    );
    assert_eq!(a.len(), pt.applied);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.name, y.name);
        assert!(
            x.to_bytes().unwrap()[..] == y.to_bytes().unwrap()[..],
            "{}: .pt and .safetensors imports differ",
            x.name
        );
    }
    from_pt
}

/// Imports `arch`'s reference weights (from both files) on both backends, runs the forward
/// and checks every level.
fn check_parity(arch: Arch) {
    let reference = Reference::generate(arch, &[]);
    let mut worst = 0.0f32;
    for (backend, device) in backends() {
        let started = Instant::now();
        let inputs = reference.inputs(&device);
        // Both layer forms: the module as trained, and the fused inference form (BN folded,
        // 1×1 convolutions as matmuls) the service runs.
        let forms: Vec<(&str, Vec<(&'static str, Tensor<3>)>)> = match arch
            .generator_config(OutputMode::MissingRegion)
        {
            Some(config) => {
                let g = import_both(&reference, arch, || config.init(&device).unwrap());
                let fused = FusedGenerator::new(&g.clone().valid()).unwrap();
                let [s0, s1, s2]: [Tensor<3>; 3] = inputs.try_into().unwrap();
                let levels = |out: GeneratorOutput| {
                    let mut levels = vec![
                        ("coarse", out.coarse),
                        ("medium", out.medium),
                        ("fine", out.fine),
                    ];
                    levels.extend(out.refined.map(|r| ("refined", r)));
                    levels
                };
                vec![
                    (
                        "module",
                        levels(g.forward([s0.clone(), s1.clone(), s2.clone()])),
                    ),
                    ("fused", levels(fused.forward([s0, s1, s2]).unwrap())),
                ]
            }
            None => {
                let pcn = import_both(&reference, arch, || PcnConfig::new().init(&device).unwrap());
                let fused = FusedPcn::new(&pcn.clone().valid()).unwrap();
                let levels = |out: PcnOutput| vec![("coarse", out.coarse), ("fine", out.fine)];
                vec![
                    ("module", levels(pcn.forward(inputs[0].clone()))),
                    ("fused", levels(fused.forward(inputs[0].clone()).unwrap())),
                ]
            }
        };
        for (form, levels) in forms {
            let diffs = reference.diffs(levels);
            let shown: Vec<String> = diffs.iter().map(|(l, d)| format!("{l} {d:.2e}")).collect();
            eprintln!(
                "parity {arch} {backend} {form}: max abs diff {} ({:.1} s)",
                shown.join(", "),
                started.elapsed().as_secs_f64()
            );
            for (level, diff) in diffs {
                assert!(
                    diff <= TOLERANCE,
                    "{arch} on {backend} ({form} form): {level} differs from PyTorch by {diff}"
                );
                worst = worst.max(diff);
            }
        }
    }
    eprintln!("parity {arch}: worst {worst:.2e}");
}

#[test]
fn pfnet_matches_pytorch() {
    check_parity(Arch::PfNet);
}

#[test]
fn pcn_matches_pytorch() {
    check_parity(Arch::Pcn);
}

#[test]
fn aranet_compact_matches_pytorch() {
    check_parity(Arch::AranetCompact);
}

#[test]
fn aranet_full_matches_pytorch() {
    check_parity(Arch::AranetFull);
}

fn pcn() -> aranet_models::Pcn {
    PcnConfig::new().init(&Device::flex()).unwrap()
}

/// The `variants` entry `name` of the reference, as (file, its JSON entry).
fn variant<'a>(reference: &'a Reference, name: &str) -> (PathBuf, &'a Value) {
    let entry = &reference.meta["variants"][name];
    (reference.path(&entry["file"]), entry)
}

#[test]
fn import_errors_name_the_tensor_and_wrappers_are_removed() {
    let reference = Reference::generate(Arch::Pcn, &["--variants"]);

    // One tensor removed: the error names it by its PyTorch key (Sequential numbering).
    let (path, entry) = variant(&reference, "missing");
    let dropped = entry["tensor"].as_str().unwrap();
    let err = import_weights(pcn(), &path, Arch::Pcn).unwrap_err();
    match &err {
        ImportError::Missing { tensors, .. } => assert!(
            tensors.iter().any(|t| t == dropped),
            "{dropped} not in {tensors:?}"
        ),
        other => panic!("expected a missing-tensor error, got {other}"),
    }
    assert!(err.to_string().contains(dropped), "{err}");

    // One tensor with another shape: named, with both shapes in PyTorch's layout.
    let (path, entry) = variant(&reference, "wrong_shape");
    let reshaped = entry["tensor"].as_str().unwrap();
    let err = import_weights(pcn(), &path, Arch::Pcn).unwrap_err();
    let ImportError::Shape {
        tensor,
        expected,
        found,
        ..
    } = &err
    else {
        panic!("expected a shape error, got {err}");
    };
    assert_eq!(tensor, reshaped);
    let bad: Vec<usize> = entry["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d.as_u64().unwrap() as usize)
        .collect();
    assert_eq!(found, &bad);
    assert_eq!(expected, &[bad[0], bad[1] - 1]);
    assert!(err.to_string().contains(reshaped), "{err}");

    // A PF-Net style checkpoint: {"epoch", "state_dict": {"module.…"}} imports as the plain file.
    let (path, _) = variant(&reference, "dataparallel");
    let (wrapped, report) = import_weights(pcn(), &path, Arch::Pcn).unwrap();
    assert_eq!(report.format, WeightFormat::Pytorch);
    assert_eq!(
        report.stripped_prefix.as_deref(),
        Some("state_dict.module.")
    );
    let (plain, _) = import_weights(pcn(), &reference.weights("pytorch"), Arch::Pcn).unwrap();
    let input = reference.inputs(&Device::flex()).remove(0);
    let a = wrapped.forward(input.clone()).fine.into_data();
    let b = plain.forward(input).fine.into_data();
    assert_eq!(a, b);

    // The PCN file is not a PF-Net: every PF-Net tensor is missing and PCN's are unexpected.
    let pfnet = Arch::PfNet
        .generator_config(OutputMode::MissingRegion)
        .unwrap()
        .init(&Device::flex())
        .unwrap();
    let err = import_weights(pfnet, &reference.weights("safetensors"), Arch::PfNet).unwrap_err();
    assert!(matches!(err, ImportError::Missing { .. }), "{err}");
}

fn aranet_cli(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_aranet"))
        .args(args)
        .output()
        .expect("run aranet")
}

fn os<S: AsRef<std::ffi::OsStr> + ?Sized>(s: &S) -> &std::ffi::OsStr {
    s.as_ref()
}

/// Writes batch item 0 of a `(B, N, 3)` fixture as an XYZ text file.
fn write_xyz(path: &Path, values: &[f32], points: usize) {
    let text: String = values[..points * 3]
        .chunks_exact(3)
        .map(|p| format!("{} {} {}\n", p[0], p[1], p[2]))
        .collect();
    std::fs::write(path, text).unwrap();
}

#[test]
fn import_cli_writes_a_model_directory_that_loads_by_path() {
    let reference = Reference::generate(Arch::AranetCompact, &[]);
    let work = tempfile::tempdir().unwrap();
    let model = work.path().join("aranet-imported");
    let weights = reference.weights("safetensors");
    let out = aranet_cli(&[
        os("import"),
        weights.as_os_str(),
        os("--arch"),
        os("aranet-compact"),
        os("--out"),
        model.as_os_str(),
    ]);
    assert!(
        out.status.success(),
        "aranet import failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let manifest = std::fs::read_to_string(model.join("model.toml")).unwrap();
    assert!(manifest.contains("arch = \"aranet-compact\""), "{manifest}");
    assert!(model.join("weights.bpk").is_file());

    // Loaded by path, the model directory gives PyTorch's output.
    let package = ModelPackage::load(&model, &Device::flex()).unwrap();
    let scales: Vec<Vec<[f32; 3]>> = reference.meta["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|entry| {
            let (values, shape) = reference.array(entry);
            values[..shape[1] * 3]
                .chunks_exact(3)
                .map(|p| [p[0], p[1], p[2]])
                .collect()
        })
        .collect();
    let predictions = package
        .completer
        .complete(&[MultiScaleCloud { scales }])
        .unwrap();
    let (expected, shape) = reference.array(&reference.meta["outputs"]["fine"]);
    let got: Vec<f32> = predictions.fine[0].iter().flatten().copied().collect();
    let diff = got
        .iter()
        .zip(&expected[..shape[1] * 3])
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(diff <= TOLERANCE, "model directory vs PyTorch: {diff}");

    // `aranet complete --model DIR` runs the service's pipeline on it.
    let (values, shape) = reference.array(&reference.meta["inputs"][0]);
    let scan = work.path().join("scan.xyz");
    write_xyz(&scan, &values, shape[1]);
    let completed = work.path().join("completed.ply");
    let out = aranet_cli(&[
        os("complete"),
        scan.as_os_str(),
        os("--model"),
        model.as_os_str(),
        os("--out"),
        completed.as_os_str(),
    ]);
    assert!(
        out.status.success(),
        "aranet complete failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(std::fs::metadata(&completed).unwrap().len() > 0);

    // An existing model is not replaced without --force; a broken file fails in one line
    // naming the tensor, and writes nothing.
    let again = aranet_cli(&[
        os("import"),
        weights.as_os_str(),
        os("--arch"),
        os("aranet-compact"),
        os("--out"),
        model.as_os_str(),
    ]);
    assert!(!again.status.success());
    let wrong = work.path().join("wrong-arch");
    let out = aranet_cli(&[
        os("import"),
        weights.as_os_str(),
        os("--arch"),
        os("aranet-full"),
        os("--out"),
        wrong.as_os_str(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("latentfeature."), "{err}");
    assert!(!wrong.exists());
}

/// Every parameter's gradient of one training step, by its PyTorch state-dict name, as a
/// row-major `[out, in]` (Linear weights transposed back from Burn's `[in, out]`).
struct NamedGrads<'a> {
    grads: &'a burn::optim::GradientsParams,
    path: Vec<String>,
    linear: Vec<bool>,
    found: std::collections::HashMap<String, (Vec<f32>, Vec<usize>)>,
}

impl burn::module::ModuleVisitor for NamedGrads<'_> {
    fn enter_module(&mut self, name: &str, container_type: &str) {
        self.path.push(name.to_string());
        self.linear.push(container_type == "Struct:Linear");
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
        self.linear.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        let Some(grad) = self.grads.get::<D>(param.id) else {
            return;
        };
        let mut path = self.path.clone();
        if let Some(last) = path.last_mut() {
            match last.as_str() {
                "gamma" => *last = "weight".into(),
                "beta" => *last = "bias".into(),
                _ => {}
            }
        }
        // The container of a parameter is the struct whose field it is.
        let grad = if self.linear.last() == Some(&true) && D == 2 {
            grad.transpose()
        } else {
            grad
        };
        let shape = grad.dims().to_vec();
        let values = grad
            .into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .expect("f32 gradient");
        self.found.insert(path.join("."), (values, shape));
    }
}

/// How far a training gradient may be from PyTorch's, relative to the parameter's largest
/// PyTorch gradient (at least 1). Burn's own autodiff of the module form is 1.1e-2 away on this
/// reference, the host encoders 1.3e-2, at the same first-layer weight; most parameters are
/// within 1e-3 (D-train-8).
const GRADIENT_TOLERANCE: f32 = 2.5e-2;

/// ARaNet-compact in training as `aranet train` runs it (the encoders on the host, train-mode
/// BatchNorm, B 8): the training loss equals PyTorch's within 1e-3, and every parameter's
/// gradient of a smooth probe of the three levels (Σ mean(level · R), R fixed) is within
/// [`GRADIENT_TOLERANCE`]. The Chamfer's own gradients are not compared: its nearest-point
/// choices flip under f32 rounding (D-train-8).
#[test]
fn training_gradients_match_pytorch() {
    let arch = Arch::AranetCompact;
    let reference = Reference::generate(arch, &["--grads", "--batch", "8"]);
    let device = Device::flex().autodiff();
    let config = arch.generator_config(OutputMode::MissingRegion).unwrap();
    let (g, _) = import_weights(
        config.init(&device).unwrap(),
        &reference.weights("pytorch"),
        arch,
    )
    .unwrap();
    let [s0, s1, s2]: [Tensor<3>; 3] = reference.inputs(&device).try_into().unwrap();
    let forward = aranet_train::encoder::forward_train(&g, [s0, s1, s2]).unwrap();
    let entry = |kind: &str, level: &str| reference.tensor3(&reference.meta[kind][level], &device);
    let terms = aranet_train::loss::reconstruction(
        &forward.out,
        [
            entry("targets", "fine"),
            entry("targets", "coarse"),
            entry("targets", "medium"),
        ],
        aranet_train::schedule::PFNET_ALPHAS[0],
    );
    let loss = aranet_train::loss::scalar(terms.loss).unwrap();
    let expected = reference.meta["loss"].as_f64().unwrap();
    assert!(
        (loss - expected).abs() <= 1e-3 * expected.max(1.0),
        "loss {loss} against PyTorch's {expected}"
    );
    let out = &forward.out;
    let probe = [
        (out.coarse.clone(), "coarse"),
        (out.medium.clone(), "medium"),
        (out.fine.clone(), "fine"),
    ]
    .into_iter()
    .map(|(level, name)| (level * entry("probes", name)).mean())
    .reduce(|a, b| a + b)
    .unwrap();
    let grads = aranet_train::trainer::generator_gradients(&g, &forward, probe.backward()).unwrap();
    let mut named = NamedGrads {
        grads: &grads,
        path: Vec::new(),
        linear: Vec::new(),
        found: Default::default(),
    };
    g.visit(&mut named);
    let wanted = reference.meta["grads"].as_object().unwrap();
    assert_eq!(
        named.found.len(),
        wanted.len(),
        "gradients: {:?}",
        named.found.keys()
    );
    let mut worst = (String::new(), 0.0f32);
    for (name, entry) in wanted {
        let (expected, shape) = reference.array(entry);
        let (got, got_shape) = named
            .found
            .get(name)
            .unwrap_or_else(|| panic!("no gradient for {name}"));
        assert_eq!(got_shape, &shape, "{name} shape");
        let scale = expected.iter().map(|g| g.abs()).fold(1.0f32, f32::max);
        let diff = got
            .iter()
            .zip(&expected)
            .map(|(a, b)| (a - b).abs() / scale)
            .fold(0.0f32, f32::max);
        assert!(diff.is_finite(), "{name}: non-finite gradient");
        if diff > worst.1 {
            worst = (name.clone(), diff);
        }
    }
    eprintln!(
        "largest relative gradient difference: {} {:.2e}",
        worst.0, worst.1
    );
    assert!(
        worst.1 <= GRADIENT_TOLERANCE,
        "{}: {:.2e}",
        worst.0,
        worst.1
    );
}
