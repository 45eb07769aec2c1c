//! PNG charts (on the synth previews' image type and its bitmap font): the loss curve of a
//! run and the error-vs-missing-ratio figure of an evaluation. Each has a title, axis labels
//! with units, tick values (x linear, y log10 with a grid line at every power of ten) and a
//! legend naming every series.

use std::path::Path;

use super::{TrainError, io_err};
use aranet_geometry::synth::preview::Image;

const W: u32 = 760;
const H: u32 = 420;
/// The plotting box: left, right, top, bottom edges in pixels.
const BOX: (f64, f64, f64, f64) = (84.0, 740.0, 36.0, 372.0);
const INK: [u8; 3] = [40, 40, 40];
const FRAME: [u8; 3] = [90, 90, 90];
const GRID: [u8; 3] = [210, 210, 210];

/// A white canvas with lines and dots on top of [`Image`].
struct Canvas {
    image: Image,
}

impl Canvas {
    fn new() -> Self {
        Self {
            image: Image::filled(W, H, [255; 3]),
        }
    }

    fn line(&mut self, a: (f64, f64), b: (f64, f64), c: [u8; 3]) {
        self.image.segment(a, b, c);
    }

    fn dot(&mut self, (x, y): (f64, f64), c: [u8; 3]) {
        for dy in -2i64..=2 {
            for dx in -2i64..=2 {
                self.image
                    .put(x.round() as i64 + dx, y.round() as i64 + dy, c);
            }
        }
    }

    /// Text whose right edge is at `x`.
    fn text_right(&mut self, x: f64, y: f64, text: &str, c: [u8; 3]) {
        let width = 8.0 * text.chars().count() as f64;
        self.image
            .text((x - width).round() as i64, y.round() as i64, text, 1, c);
    }

    /// Text centred on `x`.
    fn text_centred(&mut self, x: f64, y: f64, text: &str, c: [u8; 3]) {
        self.text_right(x + 4.0 * text.chars().count() as f64, y, text, c);
    }

    fn write(self, path: &Path) -> Result<(), TrainError> {
        Ok(self.image.write_png(path)?)
    }
}

/// One plotted series: points (x, y > 0), colour, whether to join them, its legend entry.
pub struct Series {
    /// The points.
    pub points: Vec<(f64, f64)>,
    /// RGB colour.
    pub color: [u8; 3],
    /// Joined by lines (else dots).
    pub lines: bool,
    /// Name in the legend.
    pub label: String,
}

/// The words of a chart.
pub struct Labels<'a> {
    /// Above the plot.
    pub title: &'a str,
    /// Under the x axis, with its unit.
    pub x: &'a str,
    /// Beside the y axis, with its unit.
    pub y: &'a str,
}

/// A tick value in at most six characters: `1e-3`, `0.01`, `2.5`, `126`, `12.5k`.
fn tick(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if a >= 1e4 {
        format!("{}k", (v / 1e2).round() / 10.0)
    } else if a >= 100.0 {
        format!("{}", v.round())
    } else if a >= 1.0 {
        format!("{}", (v * 10.0).round() / 10.0)
    } else if a >= 0.01 {
        format!("{}", (v * 1000.0).round() / 1000.0)
    } else {
        format!("1e{}", a.log10().round())
    }
}

/// Draws `series` on shared axes (x linear, y log10) with decade grid lines, tick values,
/// the labels and a legend.
pub fn chart(series: &[Series], labels: &Labels, path: &Path) -> Result<(), TrainError> {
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
    let (left, right, top, bottom) = BOX;
    c.image.text(left as i64, 4, labels.title, 1, INK);
    c.text_centred((left + right) / 2.0, bottom + 30.0, labels.x, INK);
    c.image.text(8, 20, labels.y, 1, INK);
    if !all.is_empty() {
        let (ylo, yhi) = (y0.floor(), y1.ceil().max(y0.floor() + 1.0));
        let xspan = (x1 - x0).max(1e-12);
        let map = |(x, y): (f64, f64)| {
            (
                left + (x - x0) / xspan * (right - left),
                bottom - (y.log10() - ylo) / (yhi - ylo) * (bottom - top),
            )
        };
        let mut d = ylo;
        while d <= yhi {
            let y = bottom - (d - ylo) / (yhi - ylo) * (bottom - top);
            c.line((left, y), (right, y), GRID);
            c.text_right(left - 6.0, y - 4.0, &tick(10f64.powf(d)), INK);
            d += 1.0;
        }
        for k in 0..=4 {
            let x = left + f64::from(k) / 4.0 * (right - left);
            c.line((x, bottom), (x, bottom + 4.0), FRAME);
            c.text_centred(
                x,
                bottom + 10.0,
                &tick(x0 + f64::from(k) / 4.0 * xspan),
                INK,
            );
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
    for (a, b) in [
        ((left, top), (right, top)),
        ((left, bottom), (right, bottom)),
        ((left, top), (left, bottom)),
        ((right, top), (right, bottom)),
    ] {
        c.line(a, b, FRAME);
    }
    legend(&mut c, series);
    c.write(path)
}

/// The series' names and colours in a box at the plot's top right.
fn legend(c: &mut Canvas, series: &[Series]) {
    let (_, right, top, _) = BOX;
    let width = series
        .iter()
        .map(|s| s.label.chars().count())
        .max()
        .unwrap_or(0) as f64
        * 8.0
        + 34.0;
    let (x, y) = (right - width - 6.0, top + 6.0);
    let height = 14.0 * series.len() as f64 + 6.0;
    for row in 0..height as i64 {
        for col in 0..width as i64 {
            c.image.put(x as i64 + col, y as i64 + row, [255; 3]);
        }
    }
    for (a, b) in [
        ((x, y), (x + width, y)),
        ((x, y + height), (x + width, y + height)),
        ((x, y), (x, y + height)),
        ((x + width, y), (x + width, y + height)),
    ] {
        c.line(a, b, GRID);
    }
    for (i, s) in series.iter().enumerate() {
        let row = y + 6.0 + 14.0 * i as f64;
        if s.lines {
            c.line((x + 6.0, row + 4.0), (x + 24.0, row + 4.0), s.color);
            c.line((x + 6.0, row + 5.0), (x + 24.0, row + 5.0), s.color);
        } else {
            c.dot((x + 15.0, row + 4.0), s.color);
        }
        c.image
            .text((x + 30.0) as i64, row as i64, &s.label, 1, INK);
    }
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
                label: "generator loss, per step".into(),
            },
            Series {
                points: smooth,
                color: [30, 80, 200],
                lines: true,
                label: "mean of the last 20 steps".into(),
            },
            Series {
                points: val,
                color: [215, 50, 35],
                lines: false,
                label: "val Chamfer x100, per epoch".into(),
            },
        ],
        &Labels {
            title: "Training loss (x100 Chamfer, PF-Net's scale)",
            x: "step",
            y: "loss (log scale)",
        },
        png,
    )
}

#[cfg(test)]
mod tests {
    use super::tick;

    #[test]
    fn ticks_are_short_and_round() {
        let cases = [
            (0.0, "0"),
            (0.001, "1e-3"),
            (0.0125, "0.013"),
            (2.5, "2.5"),
            (125.8, "126"),
            (6250.0, "6250"),
            (12_500.0, "12.5k"),
            (25_000.0, "25k"),
        ];
        for (v, want) in cases {
            assert_eq!(tick(v), want, "{v}");
        }
    }
}
