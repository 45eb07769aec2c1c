//! Cross-checks `aranet_geometry::metrics` against independent reference code: scipy cKDTree for the
//! nearest-distance metrics and POT's exact `ot.emd2` for EMD (tests/python/metrics_reference.py),
//! on random, clustered, structured, unequal-size and duplicated clouds.

use std::f32::consts::PI;
use std::fmt::Write as _;
use std::path::Path;

use aranet_geometry::cloud::Point;
use aranet_geometry::metrics::{EmdCost, NearestDistances, emd};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Deserialize;
use serde_json::json;

fn uniform(n: usize, rng: &mut ChaCha8Rng) -> Vec<Point> {
    (0..n)
        .map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0)))
        .collect()
}

/// `n` points spread by `sigma` around `centres` in turn.
fn clusters(n: usize, centres: &[Point], sigma: f32, rng: &mut ChaCha8Rng) -> Vec<Point> {
    let noise = Normal::new(0.0f32, sigma).expect("valid sigma");
    (0..n)
        .map(|i| {
            let c = centres[i % centres.len()];
            std::array::from_fn(|k| c[k] + noise.sample(rng))
        })
        .collect()
}

/// A regular `k`³ grid over [-1, 1]³.
fn grid(k: usize) -> Vec<Point> {
    let s = |i: usize| -1.0 + 2.0 * i as f32 / (k - 1) as f32;
    (0..k * k * k)
        .map(|i| [s(i % k), s(i / k % k), s(i / (k * k))])
        .collect()
}

/// `n` points on the unit sphere (Fibonacci lattice), radially jittered by up to `noise`.
fn sphere(n: usize, noise: f32, rng: &mut ChaCha8Rng) -> Vec<Point> {
    let golden = PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - z * z).sqrt();
            let t = golden * i as f32;
            let s = 1.0 + noise * rng.random_range(-1.0..=1.0f32);
            [s * r * t.cos(), s * r * t.sin(), s * z]
        })
        .collect()
}

/// `n / 3` random points, each three times.
fn tripled(n: usize, rng: &mut ChaCha8Rng) -> Vec<Point> {
    uniform(n / 3, rng)
        .into_iter()
        .flat_map(|p| [p; 3])
        .collect()
}

fn write_xyz(path: &Path, points: &[Point]) {
    let mut s = String::new();
    for p in points {
        // `{}` on f32 prints the shortest string that reads back to the same f32.
        writeln!(s, "{} {} {}", p[0], p[1], p[2]).expect("write to String");
    }
    std::fs::write(path, s).expect("write cloud");
}

struct Case {
    name: &'static str,
    pred: Vec<Point>,
    gt: Vec<Point>,
    tau: f64,
    emd: Option<EmdCost>,
}

#[derive(Deserialize)]
struct Reference {
    name: String,
    gt_to_pre: f64,
    pre_to_gt: f64,
    chamfer_l2: f64,
    chamfer_l1: f64,
    hausdorff: f64,
    precision: f64,
    recall: f64,
    f_score: f64,
    boundary_pred: usize,
    boundary_gt: usize,
    emd: Option<f64>,
}

fn cases() -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(20240611);
    let r = &mut rng;
    let centres = uniform(8, r);
    let case = |name, pred, gt, tau, emd| Case {
        name,
        pred,
        gt,
        tau,
        emd,
    };
    vec![
        case(
            "uniform_2048x512",
            uniform(2048, r),
            uniform(512, r),
            0.1,
            None,
        ),
        case(
            "uniform_2048x2048",
            uniform(2048, r),
            uniform(2048, r),
            0.1,
            None,
        ),
        case(
            "uniform_30000x20000_tree",
            uniform(30_000, r),
            uniform(20_000, r),
            0.03,
            None,
        ),
        case(
            "clusters_1024",
            clusters(1024, &centres, 0.05, r),
            clusters(1024, &centres, 0.05, r),
            0.02,
            Some(EmdCost::Euclidean),
        ),
        case(
            "grid_vs_sphere_512",
            grid(8),
            sphere(512, 0.0, r),
            0.2,
            Some(EmdCost::Euclidean),
        ),
        case(
            "noisy_sphere_1000x700",
            sphere(1000, 0.02, r),
            sphere(700, 0.0, r),
            0.05,
            None,
        ),
        case(
            "tripled_vs_uniform_900",
            tripled(900, r),
            uniform(900, r),
            0.1,
            Some(EmdCost::Euclidean),
        ),
        case(
            "emd_uniform_64",
            uniform(64, r),
            uniform(64, r),
            0.2,
            Some(EmdCost::Euclidean),
        ),
        case(
            "emd_uniform_256_sq",
            uniform(256, r),
            uniform(256, r),
            0.2,
            Some(EmdCost::SquaredEuclidean),
        ),
        case(
            "emd_uniform_1024",
            uniform(1024, r),
            uniform(1024, r),
            0.1,
            Some(EmdCost::Euclidean),
        ),
        case(
            "emd_sphere_vs_clusters_512",
            sphere(512, 0.01, r),
            clusters(512, &centres, 0.1, r),
            0.1,
            Some(EmdCost::Euclidean),
        ),
    ]
}

fn rel_err(got: f64, want: f64) -> f64 {
    (got - want).abs() / want.abs().max(1e-300)
}

#[test]
fn metrics_match_scipy_and_pot() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cases = cases();
    let manifest: Vec<_> = cases
        .iter()
        .map(|c| {
            let pred = dir.path().join(format!("{}_pred.xyz", c.name));
            let gt = dir.path().join(format!("{}_gt.xyz", c.name));
            write_xyz(&pred, &c.pred);
            write_xyz(&gt, &c.gt);
            let emd = c.emd.map(|e| match e {
                EmdCost::Euclidean => "euclidean",
                EmdCost::SquaredEuclidean => "sqeuclidean",
            });
            json!({"name": c.name, "pred": pred, "gt": gt, "tau": c.tau, "emd": emd})
        })
        .collect();
    let manifest_path = dir.path().join("cases.json");
    std::fs::write(&manifest_path, serde_json::to_vec(&manifest).expect("json"))
        .expect("write manifest");
    let out = crate::python::run_python("metrics_reference.py", &[manifest_path.as_os_str()]);
    let refs: Vec<Reference> = serde_json::from_str(&out).expect("reference JSON");
    assert_eq!(refs.len(), cases.len());

    for (c, r) in cases.iter().zip(&refs) {
        assert_eq!(c.name, r.name);
        let nd = NearestDistances::compute(&c.pred, &c.gt).expect("metrics");
        let m = nd.metrics(c.tau);
        let mut worst = 0.0f64;
        for (what, got, want) in [
            ("gt_to_pre", m.gt_to_pre, r.gt_to_pre),
            ("pre_to_gt", m.pre_to_gt, r.pre_to_gt),
            ("chamfer_l2", m.chamfer_l2, r.chamfer_l2),
            ("chamfer_l1", m.chamfer_l1, r.chamfer_l1),
            ("hausdorff", m.hausdorff, r.hausdorff),
        ] {
            worst = worst.max(rel_err(got, want));
            assert!(
                rel_err(got, want) < 1e-5,
                "{}: {what} = {got}, scipy {want}",
                c.name
            );
        }
        eprintln!("{}: worst Chamfer/Hausdorff rel err {worst:.1e}", c.name);
        // F-score: identical counts, except points within float rounding of τ.
        let f = nd.f_score(c.tau);
        let mismatched = |got: f64, want: f64, n: usize| ((got - want).abs() * n as f64).round();
        assert!(
            mismatched(f.precision, r.precision, c.pred.len()) <= r.boundary_pred as f64,
            "{}: precision {} vs {}",
            c.name,
            f.precision,
            r.precision
        );
        assert!(
            mismatched(f.recall, r.recall, c.gt.len()) <= r.boundary_gt as f64,
            "{}: recall {} vs {}",
            c.name,
            f.recall,
            r.recall
        );
        if r.boundary_pred + r.boundary_gt == 0 {
            assert!(
                rel_err(f.f, r.f_score) < 1e-12,
                "{}: F {} vs {}",
                c.name,
                f.f,
                r.f_score
            );
        }
        assert!(
            f.f > 0.0 && f.f < 1.0,
            "{}: τ should make F informative, F = {}",
            c.name,
            f.f
        );

        if let Some(cost) = c.emd {
            let want = r.emd.expect("reference EMD");
            let got = emd(&c.pred, &c.gt, cost).expect("emd");
            eprintln!(
                "{}: EMD {} vs POT {want}: rel err {:.1e}, certified gap {:.1e}",
                c.name,
                got.mean_cost,
                rel_err(got.mean_cost, want),
                got.gap / got.mean_cost
            );
            assert!(
                rel_err(got.mean_cost, want) < 1e-3,
                "{}: EMD {} vs POT {want}",
                c.name,
                got.mean_cost
            );
            // Never better than the exact optimum (beyond f32 rounding of the costs).
            assert!(
                got.mean_cost >= want * (1.0 - 1e-6),
                "{}: below optimum",
                c.name
            );
            let mut perm = got.assignment.clone();
            perm.sort_unstable();
            assert!(
                perm.iter().enumerate().all(|(i, &j)| i == j),
                "{}: not a bijection",
                c.name
            );
        }
    }
}
