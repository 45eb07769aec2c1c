//! PNG charts (written by the synth previews' PNG writer): the loss curve of a run and the error-vs-missing
//! ratio figure of an evaluation. No text is drawn; horizontal grid lines mark each power of
//! ten of the (log-scaled) y axis, and docs/training.md describes the axes.

use std::path::Path;

use super::{TrainError, io_err};
use aranet_geometry::synth::preview::Image;

const W: usize = 720;
const H: usize = 360;
const MARGIN: usize = 24;

/// A white RGB canvas with a plotting box.
struct Canvas {
    rgb: Vec<u8>,
}

impl Canvas {
    fn new() -> Self {
        Self {
            rgb: vec![255; W * H * 3],
        }
    }

    fn put(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < W && y < H {
            let i = (y * W + x) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
            if x >= 0.0 && y >= 0.0 {
                self.put(x.round() as usize, y.round() as usize, c);
            }
        }
    }

    fn dot(&mut self, (x, y): (f64, f64), c: [u8; 3]) {
        for dy in -2i64..=2 {
            for dx in -2i64..=2 {
                let (px, py) = (x.round() as i64 + dx, y.round() as i64 + dy);
                if px >= 0 && py >= 0 {
                    self.put(px as usize, py as usize, c);
                }
            }
        }
    }

    fn write(self, path: &Path) -> Result<(), TrainError> {
        let image = Image {
            width: W as u32,
            height: H as u32,
            rgb: self.rgb,
        };
        Ok(image.write_png(path)?)
    }
}

/// One plotted series: points (x, y > 0), colour, and whether to join them.
pub struct Series {
    /// The points.
    pub points: Vec<(f64, f64)>,
    /// RGB colour.
    pub color: [u8; 3],
    /// Joined by lines (else dots).
    pub lines: bool,
}

/// Draws `series` on shared axes (x linear, y log10) with decade grid lines.
pub fn chart(series: &[Series], path: &Path) -> Result<(), TrainError> {
    let mut c = Canvas::new();
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|&(x, y)| x.is_finite() && y.is_finite() && y > 0.0)
        .collect();
    let (x0, x1) = all
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.0), b.max(p.0))
        });
    let (y0, y1) = all
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.1.log10()), b.max(p.1.log10()))
        });
    let (left, right, top, bottom) = (
        MARGIN as f64,
        (W - MARGIN) as f64,
        MARGIN as f64,
        (H - MARGIN) as f64,
    );
    let grey = [200, 200, 200];
    for (a, b) in [
        ((left, top), (right, top)),
        ((left, bottom), (right, bottom)),
        ((left, top), (left, bottom)),
        ((right, top), (right, bottom)),
    ] {
        c.line(a, b, [90, 90, 90]);
    }
    if !all.is_empty() {
        let (ylo, yhi) = (y0.floor(), y1.ceil().max(y0.floor() + 1.0));
        let xspan = (x1 - x0).max(1e-12);
        let map = |(x, y): (f64, f64)| {
            (
                left + (x - x0) / xspan * (right - left),
                bottom - (y.log10() - ylo) / (yhi - ylo) * (bottom - top),
            )
        };
        let mut d = ylo + 1.0;
        while d < yhi {
            let y = bottom - (d - ylo) / (yhi - ylo) * (bottom - top);
            c.line((left, y), (right, y), grey);
            d += 1.0;
        }
        for s in series {
            let pts: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|&(x, y)| x.is_finite() && y.is_finite() && y > 0.0)
                .map(map)
                .collect();
            if s.lines && pts.len() > 1 {
                for w in pts.windows(2) {
                    c.line(w[0], w[1], s.color);
                }
            } else {
                for &p in &pts {
                    c.dot(p, s.color);
                }
            }
        }
    }
    c.write(path)
}

/// The loss curve of a run from its JSONL log: generator loss per step (light blue), its
/// running mean over 20 steps (blue) and the validation Chamfer ×100 per epoch (red dots,
/// ½(Gt→Pre + Pre→Gt)·100, the scale of the loss's Chamfer term).
pub fn write_loss_curve(log: &Path, png: &Path) -> Result<(), TrainError> {
    let text = std::fs::read_to_string(log).map_err(|e| io_err(log, e))?;
    let mut steps = Vec::new();
    let mut val = Vec::new();
    for v in text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
    {
        let step = v
            .get("step")
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(0.0);
        match v.get("type").and_then(serde_json::Value::as_str) {
            Some("step") => {
                if let Some(l) = v
                    .pointer("/losses/loss_g")
                    .and_then(serde_json::Value::as_f64)
                {
                    steps.push((step, l));
                }
            }
            Some("epoch") => {
                let g = v
                    .pointer("/val/gt_to_pre")
                    .and_then(serde_json::Value::as_f64);
                let p = v
                    .pointer("/val/pre_to_gt")
                    .and_then(serde_json::Value::as_f64);
                if let (Some(g), Some(p)) = (g, p) {
                    val.push((step, 50.0 * (g + p)));
                }
            }
            _ => {}
        }
    }
    let smooth: Vec<(f64, f64)> = (0..steps.len())
        .map(|i| {
            let w = &steps[i.saturating_sub(19)..=i];
            (
                steps[i].0,
                w.iter().map(|p| p.1).sum::<f64>() / w.len() as f64,
            )
        })
        .collect();
    chart(
        &[
            Series {
                points: steps,
                color: [170, 200, 235],
                lines: true,
            },
            Series {
                points: smooth,
                color: [30, 80, 200],
                lines: true,
            },
            Series {
                points: val,
                color: [215, 50, 35],
                lines: false,
            },
        ],
        png,
    )
}
