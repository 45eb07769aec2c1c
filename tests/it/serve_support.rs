//! Helpers of the service integration tests: small seeded model directories, the real
//! `aranet serve` binary on 127.0.0.1 with ephemeral ports (killed on drop), test scans.

use std::ffi::OsStr;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use aranet_core::{Arch, InputMode, OutputKind};
use aranet_geometry::cloud::{Point, PointCloud};
use aranet_geometry::io::ply::{PlyEncoding, write_ply};
use aranet_models::package::{Manifest, write_seeded};
use aranet_models::{GeneratorConfig, OutputMode};
use aranet_serve::grpc::proto::aranet::completion_service_client::CompletionServiceClient;
use burn::tensor::Device;

/// The gRPC completion client.
pub(crate) type CompletionClient = CompletionServiceClient<tonic::transport::Channel>;

/// A tiny ARaNet (compact topology, narrow widths, 256/128/64 input scales).
pub(crate) fn tiny_manifest(name: &str, version: &str) -> Manifest {
    Manifest {
        name: name.into(),
        arch: Arch::AranetCompact,
        version: version.into(),
        input_points: 256,
        input_mode: InputMode::Resample,
        pose_frame: Default::default(),
        output_mode: OutputKind::MissingRegion,
        weights: "weights.bpk".into(),
        discriminator: None,
        training_data_hash: Some("seeded-test".into()),
        generator: Some(GeneratorConfig {
            point_scales: vec![256, 128, 64],
            encoder_channels: vec![8, 8, 16, 16, 32, 32],
            trunk_channels: vec![64, 32, 32],
            medium_channels: 8,
            fine_channels: vec![16, 8],
            refinement_channels: Some(vec![8, 16]),
            ..GeneratorConfig::aranet_compact(OutputMode::MissingRegion)
        }),
        pcn: None,
        calibration: None,
        surface_k: None,
        stray_factor: None,
        hole_gate: None,
        familiarity: None,
        latent_heads: None,
        backend: Default::default(),
        precision: Default::default(),
    }
}

/// Writes `manifest` with weights from `seed` as `root/<dir>`.
pub(crate) fn add_model(root: &Path, dir: &str, manifest: &Manifest, seed: u64) -> PathBuf {
    let path = root.join(dir);
    write_seeded(&path, manifest, seed, &Device::flex()).expect("write a seeded model");
    path
}

/// A repository with one tiny model called `rail`.
pub(crate) fn repository() -> tempfile::TempDir {
    let root = tempfile::tempdir().unwrap();
    add_model(root.path(), "rail", &tiny_manifest("rail", "1"), 7);
    root
}

/// A running `aranet serve`, killed when dropped.
pub(crate) struct Server {
    child: Child,
    /// `http://127.0.0.1:PORT`.
    pub base: String,
    /// `http://127.0.0.1:PORT` of the gRPC listener.
    pub grpc: String,
    /// `127.0.0.1:PORT` where `/metrics` answers: the ops listener when `--metrics` started one,
    /// else the REST listener.
    pub ops: Option<String>,
    /// Where its logs go.
    pub log: PathBuf,
    _logdir: tempfile::TempDir,
}

impl Server {
    /// Starts `aranet serve --models MODELS --http 127.0.0.1:0` plus `extra` flags and `env`.
    pub(crate) fn start(models: &Path, extra: &[&str], env: &[(&str, &str)]) -> Server {
        let mut args: Vec<&OsStr> = vec!["serve".as_ref(), "--models".as_ref(), models.as_ref()];
        args.extend(["--http", "127.0.0.1:0", "--grpc", "127.0.0.1:0"].map(OsStr::new));
        args.extend(extra.iter().map(OsStr::new));
        Server::spawn(&args, env)
    }

    /// Starts `aranet ARGS` (a `serve` command line that listens on 127.0.0.1) with `env`.
    pub(crate) fn spawn(args: &[&OsStr], env: &[(&str, &str)]) -> Server {
        let logdir = tempfile::tempdir().unwrap();
        let log = logdir.path().join("server.log");
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_aranet"));
        cmd.args(args)
            .env_remove("ARANET_API_KEYS")
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).unwrap());
        let mut child = cmd.spawn().expect("spawn aranet serve");
        let stdout = child.stdout.take().unwrap();
        let mut line = String::new();
        BufReader::new(stdout).read_line(&mut line).unwrap();
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
            let _ = child.kill();
            panic!(
                "server did not start: {line:?}\n{}",
                std::fs::read_to_string(&log).unwrap_or_default()
            );
        };
        Server {
            base: format!("http://{}", v["http"].as_str().unwrap()),
            grpc: format!("http://{}", v["grpc"].as_str().unwrap()),
            ops: v["metrics"].as_str().map(str::to_string),
            child,
            log,
            _logdir: logdir,
        }
    }

    /// Runs `tests/python/SCRIPT` with the REST and gRPC `host:port` first and then `args`;
    /// the JSON it prints. Fails the test, with the server's log, when the script fails.
    pub(crate) fn python_report(
        &self,
        script: &str,
        args: &[&std::ffi::OsStr],
    ) -> serde_json::Value {
        let strip = |u: &str| u.trim_start_matches("http://").to_string();
        let out = crate::common::python()
            .arg(crate::common::python_script(script))
            .args([strip(&self.base), strip(&self.grpc)])
            .args(args)
            .output()
            .unwrap_or_else(|e| panic!("run tests/python/{script}: {e}"));
        assert!(
            out.status.success(),
            "{}\n{}",
            String::from_utf8_lossy(&out.stderr),
            self.logs()
        );
        serde_json::from_slice(&out.stdout).unwrap()
    }

    /// `base + path`.
    pub(crate) fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// GETs `path` and parses the JSON answer, whatever its status.
    pub(crate) fn get_json(&self, path: &str) -> serde_json::Value {
        client().get(self.url(path)).send().unwrap().json().unwrap()
    }

    /// POSTs `body` as JSON to `path` and parses the JSON answer, whatever its status.
    pub(crate) fn post_json(&self, path: &str, body: &serde_json::Value) -> serde_json::Value {
        client()
            .post(self.url(path))
            .json(body)
            .send()
            .unwrap()
            .json()
            .unwrap()
    }

    /// Runs `f` with a gRPC completion client of this server, on a runtime of its own.
    pub(crate) fn with_grpc<T>(&self, f: impl AsyncFnOnce(CompletionClient) -> T) -> T {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
            .block_on(async {
                f(CompletionClient::connect(self.grpc.clone()).await.unwrap()).await
            })
    }

    /// An OIP v2 inference over REST with the scan as a JSON FP32 tensor and `parameters`:
    /// the status code and the JSON answer.
    pub(crate) fn oip_infer_json(
        &self,
        model: &str,
        scan: &[Point],
        parameters: serde_json::Value,
    ) -> (u16, serde_json::Value) {
        let body = serde_json::json!({"parameters": parameters, "inputs": [{"name": "points",
            "shape": [scan.len(), 3], "datatype": "FP32",
            "data": scan.iter().flatten().collect::<Vec<_>>()}]});
        let r = client()
            .post(self.url(&format!("/v2/models/{model}/infer")))
            .json(&body)
            .send()
            .unwrap();
        (r.status().as_u16(), r.json().unwrap())
    }

    /// The text of `/metrics`.
    pub(crate) fn metrics_text(&self) -> String {
        client()
            .get(self.url("/metrics"))
            .send()
            .unwrap()
            .text()
            .unwrap()
    }

    /// The value of one sample line of `/metrics`, e.g. `aranet_ready` or
    /// `name{label="v"}` (0 when absent).
    pub(crate) fn metric(&self, sample: &str) -> f64 {
        self.metrics_text()
            .lines()
            .find_map(|l| l.strip_prefix(sample)?.trim().parse().ok())
            .unwrap_or(0.0)
    }

    /// Sends SIGTERM.
    pub(crate) fn terminate(&self) {
        let status = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
    }

    /// Waits for the process to exit (up to `limit`) and returns its exit code.
    pub(crate) fn wait(&mut self, limit: Duration) -> Option<i32> {
        let until = std::time::Instant::now() + limit;
        while std::time::Instant::now() < until {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// The server's process id.
    pub(crate) fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The server's peak resident set size (`VmHWM`), in KiB.
    pub(crate) fn peak_rss_kib(&self) -> u64 {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).unwrap();
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmHWM:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .expect("VmHWM in /proc/PID/status")
    }

    /// The server's log so far.
    pub(crate) fn logs(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `n` points on a sphere of `radius` around `centre` (a scanner's millimetres).
pub(crate) fn sphere(n: usize, radius: f32, centre: [f32; 3]) -> Vec<[f32; 3]> {
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let y = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - y * y).sqrt();
            let t = golden * i as f32;
            [
                centre[0] + radius * r * t.cos(),
                centre[1] + radius * y,
                centre[2] + radius * r * t.sin(),
            ]
        })
        .collect()
}

/// The half of `points` with y below the centre's (a scan missing its top).
pub(crate) fn lower_half(points: &[[f32; 3]], centre_y: f32) -> Vec<[f32; 3]> {
    points.iter().copied().filter(|p| p[1] < centre_y).collect()
}

/// A blocking HTTP client with a generous timeout.
pub(crate) fn client() -> reqwest::blocking::Client {
    reqwest::blocking::Client::builder()
        .timeout(Duration::from_secs(60))
        .build()
        .unwrap()
}

/// The error message of an answer that must be a 400 `invalid_argument`.
pub(crate) fn bad_request_message(response: reqwest::blocking::Response) -> String {
    assert_eq!(response.status(), reqwest::StatusCode::BAD_REQUEST);
    let body: serde_json::Value = response.json().unwrap();
    assert_eq!(body["error"]["code"], "invalid_argument", "{body}");
    body["error"]["message"].as_str().unwrap().to_string()
}

/// Writes `points` to `path` as a binary little-endian PLY file.
pub(crate) fn write_ply_file(path: &Path, points: &[Point]) {
    let mut bytes = Vec::new();
    write_ply(
        &PointCloud::from_points(points.to_vec()),
        PlyEncoding::BinaryLittleEndian,
        &[],
        &mut bytes,
    )
    .unwrap();
    std::fs::write(path, bytes).unwrap();
}

/// A scan at survey coordinates in LAS `version`: the lower half of a 3 m sphere 5.4·10⁶ m
/// east, stored at 0.1 mm steps with a WKT coordinate reference system.
pub(crate) fn survey_scan(version: (u8, u8)) -> aranet_geometry::io::Located {
    use aranet_geometry::cloud::PointCloud;
    use aranet_geometry::io::FileFrame;
    use aranet_geometry::io::las::{LasFrame, LasVlr};
    aranet_geometry::io::Located {
        cloud: PointCloud::from_points(lower_half(&sphere(2400, 3.0, [0.0; 3]), 0.0)),
        origin: [5_432_100.0, 612_345.0, 250.0],
        frame: Some(FileFrame::Las(LasFrame {
            version,
            point_format: 0,
            scale: [1e-4; 3],
            offset: [5_432_000.0, 612_000.0, 0.0],
            vlrs: vec![LasVlr {
                user_id: "LASF_Projection".into(),
                record_id: 2112,
                description: "OGC WKT".into(),
                data: b"PROJCS[\"ETRS89 / UTM zone 32N\"]\0".to_vec(),
            }],
        })),
    }
}
