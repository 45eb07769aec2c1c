//! The latency-vs-rate chart: p50/p95/p99 of each step against its offered rate, drawn into
//! an RGB raster (8×8 bitmap font for labels) and written as PNG.

use crate::LoadError;
use crate::report::{Percentiles, StepSummary};
use font8x8::{BASIC_FONTS, UnicodeFonts};
use std::io::BufWriter;
use std::path::Path;

type Rgb = [u8; 3];

const WHITE: Rgb = [255, 255, 255];
const BLACK: Rgb = [20, 20, 20];
const GRID: Rgb = [225, 225, 225];
/// Picks one percentile out of a step's latency.
type Pick = fn(&Percentiles) -> f64;
/// Series drawn: label, colour, which percentile.
const SERIES: [(&str, Rgb, Pick); 3] = [
    ("p50", [31, 119, 180], |p| p.p50),
    ("p95", [255, 127, 14], |p| p.p95),
    ("p99", [214, 39, 40], |p| p.p99),
];

/// An RGB raster.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Canvas {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major RGB bytes.
    pub rgb: Vec<u8>,
}

impl Canvas {
    fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            rgb: WHITE.repeat(width * height),
        }
    }

    /// The colour at (x, y).
    pub fn pixel(&self, x: usize, y: usize) -> Rgb {
        let i = (y * self.width + x) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if (0..self.width as i64).contains(&x) && (0..self.height as i64).contains(&y) {
            let i = (y as usize * self.width + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    fn rect(&mut self, x: i64, y: i64, w: i64, h: i64, c: Rgb) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.set(xx, yy, c);
            }
        }
    }

    /// A line `thick` pixels wide (square brush), by stepping along its longer axis.
    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), thick: i64, c: Rgb) {
        let steps = (x1 - x0).abs().max((y1 - y0).abs()).ceil().max(1.0) as i64;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
            self.rect(
                x.round() as i64 - thick / 2,
                y.round() as i64 - thick / 2,
                thick,
                thick,
                c,
            );
        }
    }

    /// Text with its top-left corner at (x, y), each font pixel drawn `scale`×`scale`.
    fn text(&mut self, x: i64, y: i64, s: &str, scale: i64, c: Rgb) {
        for (k, ch) in s.chars().enumerate() {
            let glyph = BASIC_FONTS.get(ch).unwrap_or([0; 8]);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        let gx = x + (k as i64 * 8 + col) * scale;
                        self.rect(gx, y + row as i64 * scale, scale, scale, c);
                    }
                }
            }
        }
    }

    /// Writes the raster as an 8-bit RGB PNG.
    pub fn write_png(&self, path: &Path) -> Result<(), LoadError> {
        let file = std::fs::File::create(path).map_err(|source| LoadError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut enc =
            png::Encoder::new(BufWriter::new(file), self.width as u32, self.height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&self.rgb)?;
        writer.finish()?;
        Ok(())
    }
}

/// Tick spacing of 1, 2 or 5 × 10ᵏ giving about five intervals up to `max`, and the axis end
/// (the first tick at or above `max`).
fn ticks(max: f64) -> (f64, f64) {
    let max = if max > 0.0 && max.is_finite() {
        max
    } else {
        1.0
    };
    let raw = max / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|&s| s >= raw)
        .unwrap_or(10.0 * mag);
    (step, (max / step).ceil() * step)
}

fn label(v: f64) -> String {
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Draws p50/p95/p99 latency (ms) against offered rate (req/s), one marker per step.
pub fn latency_vs_rate(steps: &[StepSummary], title: &str) -> Canvas {
    let (w, h) = (900i64, 560i64);
    let (left, right, top, bottom) = (90i64, 760i64, 60i64, 480i64);
    let mut c = Canvas::new(w as usize, h as usize);
    let (xstep, xmax) = ticks(steps.iter().map(|s| s.offered_rps).fold(0.0, f64::max));
    let (ystep, ymax) = ticks(
        steps
            .iter()
            .filter_map(|s| s.latency_ms.map(|p| p.p99))
            .fold(0.0, f64::max),
    );
    let px = |v: f64| left as f64 + v / xmax * (right - left) as f64;
    let py = |v: f64| bottom as f64 - v / ymax * (bottom - top) as f64;
    for k in 0..=(xmax / xstep).round() as i64 {
        let v = k as f64 * xstep;
        let x = px(v).round() as i64;
        c.rect(x, top, 1, bottom - top, GRID);
        let s = label(v);
        c.text(x - 4 * s.len() as i64, bottom + 8, &s, 1, BLACK);
    }
    for k in 0..=(ymax / ystep).round() as i64 {
        let v = k as f64 * ystep;
        let y = py(v).round() as i64;
        c.rect(left, y, right - left, 1, GRID);
        let s = label(v);
        c.text(left - 8 - 8 * s.len() as i64, y - 4, &s, 1, BLACK);
    }
    c.rect(left, top, 2, bottom - top + 1, BLACK);
    c.rect(left, bottom, right - left + 1, 2, BLACK);
    c.text(left, 16, title, 2, BLACK);
    c.text(
        left - 60,
        top - 18,
        "latency (ms, from intended send)",
        1,
        BLACK,
    );
    c.text(
        (left + right) / 2 - 80,
        bottom + 30,
        "offered rate (req/s)",
        2,
        BLACK,
    );
    for (k, (name, color, pick)) in SERIES.iter().enumerate() {
        let points: Vec<(f64, f64)> = steps
            .iter()
            .filter_map(|s| s.latency_ms.map(|p| (px(s.offered_rps), py(pick(&p)))))
            .collect();
        for pair in points.windows(2) {
            c.line(pair[0], pair[1], 2, *color);
        }
        for &(x, y) in &points {
            c.rect(x.round() as i64 - 3, y.round() as i64 - 3, 7, 7, *color);
        }
        let ly = top + 10 + 24 * k as i64;
        c.rect(right + 20, ly, 24, 8, *color);
        c.text(right + 52, ly, name, 1, BLACK);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(rate: f64, p50: f64) -> StepSummary {
        StepSummary {
            offered_rps: rate,
            scheduled: 10,
            ok: 10,
            throughput_rps: rate,
            codes: [("200".to_string(), 10)].into(),
            latency_ms: Some(Percentiles {
                p50,
                p90: p50 * 1.5,
                p95: p50 * 2.0,
                p99: p50 * 3.0,
                p999: p50 * 3.0,
                max: p50 * 3.0,
                mean: p50,
            }),
            max_send_lag_ms: 0.0,
            elapsed_s: 1.0,
            server: None,
        }
    }

    #[test]
    fn ticks_are_round_and_cover_the_maximum() {
        assert_eq!(ticks(47.0), (10.0, 50.0));
        assert_eq!(ticks(100.0), (20.0, 100.0));
        assert_eq!(ticks(0.7), (0.2, 0.8));
        assert_eq!(ticks(0.0), (0.2, 1.0));
        assert_eq!(label(0.2), "0.2");
        assert_eq!(label(20.0), "20");
    }

    #[test]
    fn every_series_is_drawn_where_its_values_lie() {
        let steps = [step(10.0, 5.0), step(20.0, 8.0), step(40.0, 30.0)];
        let c = latency_vs_rate(&steps, "t");
        for (_, color, _) in SERIES {
            let n = c.rgb.chunks_exact(3).filter(|p| *p == color).count();
            assert!(n > 100, "{color:?} drawn on {n} pixels");
        }
        // Axes end at 40 req/s and 100 ms (p99 max 90): the p99 marker of the last step sits
        // at the right edge, 90 % of the way up.
        let (x, y) = (760.0, 480.0 - 0.9 * 420.0);
        assert_eq!(c.pixel(x as usize, y as usize), SERIES[2].1);
        // Nothing is drawn in the far corner of the plot area, above the lines at low rate.
        assert_eq!(c.pixel(100, 70), WHITE);
    }

    #[test]
    fn png_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.png");
        let c = latency_vs_rate(&[step(5.0, 1.0)], "one step");
        c.write_png(&path).unwrap();
        let decoder =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
        let reader = decoder.read_info().unwrap();
        assert_eq!((reader.info().width, reader.info().height), (900, 560));
    }
}
