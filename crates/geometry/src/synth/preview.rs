//! PNG previews of clouds: orthographic oblique view, depth-shaded disc splats with a
//! z-buffer, one or more panels side by side sharing one framing so they line up.

use super::SynthError;
use crate::cloud::PointCloud;
use std::io::BufWriter;
use std::path::Path;

/// Colours used by the dataset previews.
pub mod colors {
    /// Complete cloud.
    pub const COMPLETE: [u8; 3] = [70, 110, 160];
    /// Partial (observed) cloud.
    pub const PARTIAL: [u8; 3] = [30, 80, 200];
    /// Missing region.
    pub const MISSING: [u8; 3] = [215, 50, 35];
    /// Added outliers.
    pub const OUTLIER: [u8; 3] = [245, 150, 0];
    /// Faint context drawn behind the missing region.
    pub const CONTEXT: [u8; 3] = [185, 190, 200];
}

/// Points drawn in one colour.
#[derive(Debug, Clone, Copy)]
pub struct Layer<'a> {
    /// The points.
    pub cloud: &'a PointCloud,
    /// Base colour, shaded by depth.
    pub color: [u8; 3],
}

/// Viewing direction: the camera sits at this azimuth (from +x towards +y) and elevation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Azimuth in degrees.
    pub azimuth_deg: f64,
    /// Elevation in degrees.
    pub elevation_deg: f64,
}

impl Default for View {
    fn default() -> Self {
        Self {
            azimuth_deg: -65.0,
            elevation_deg: 32.0,
        }
    }
}

/// An RGB image.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major RGB bytes.
    pub rgb: Vec<u8>,
}

impl Image {
    /// A `width × height` image of one colour.
    pub fn filled(width: u32, height: u32, color: [u8; 3]) -> Image {
        Image {
            width,
            height,
            rgb: color.repeat(width as usize * height as usize),
        }
    }

    /// Sets one pixel; pixels outside the image are ignored.
    pub fn put(&mut self, x: i64, y: i64, color: [u8; 3]) {
        if (0..i64::from(self.width)).contains(&x) && (0..i64::from(self.height)).contains(&y) {
            let i = (y as usize * self.width as usize + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&color);
        }
    }

    /// Draws a one-pixel line from `a` to `b` (pixel coordinates); what falls outside is skipped.
    pub fn segment(&mut self, a: (f64, f64), b: (f64, f64), color: [u8; 3]) {
        let steps = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().max(1.0) as usize;
        for i in 0..=steps {
            let t = i as f64 / steps as f64;
            let x = a.0 + (b.0 - a.0) * t;
            let y = a.1 + (b.1 - a.1) * t;
            self.put(x.round() as i64, y.round() as i64, color);
        }
    }

    /// Draws `text` in an 8 × 8 bitmap font magnified `scale` times, its top-left corner at
    /// (x, y); characters the font lacks are left blank. Returns the width drawn in pixels.
    pub fn text(&mut self, x: i64, y: i64, text: &str, scale: u32, color: [u8; 3]) -> i64 {
        use font8x8::UnicodeFonts;
        let s = i64::from(scale.max(1));
        let mut cursor = x;
        for ch in text.chars() {
            let glyph = font8x8::BASIC_FONTS
                .get(ch)
                .or_else(|| font8x8::LATIN_FONTS.get(ch))
                .or_else(|| font8x8::GREEK_FONTS.get(ch))
                .unwrap_or([0; 8]);
            for (row, bits) in (0i64..).zip(glyph) {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        for (dy, dx) in (0..s).flat_map(|dy| (0..s).map(move |dx| (dy, dx))) {
                            self.put(cursor + col * s + dx, y + row * s + dy, color);
                        }
                    }
                }
            }
            cursor += 8 * s;
        }
        cursor - x
    }

    /// The images one below the other, on the background, each left-aligned.
    pub fn stack(images: &[Image]) -> Image {
        let width = images.iter().map(|i| i.width).max().unwrap_or(0);
        let height = images.iter().map(|i| i.height).sum();
        let row = width as usize * 3;
        let mut rgb = vec![248u8; row * height as usize];
        let mut y0 = 0;
        for image in images {
            let w = image.width as usize * 3;
            for (y, line) in image.rgb.chunks_exact(w.max(1)).enumerate() {
                rgb[(y0 + y) * row..][..w].copy_from_slice(line);
            }
            y0 += image.height as usize;
        }
        Image { width, height, rgb }
    }

    /// Writes the image as an 8-bit RGB PNG.
    pub fn write_png(&self, path: &Path) -> Result<(), SynthError> {
        let io = |source| SynthError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::create(path).map_err(io)?;
        let mut enc = png::Encoder::new(BufWriter::new(file), self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&self.rgb)?;
        writer.finish()?;
        Ok(())
    }
}

/// Colours of the x, y and z axes in a panel's axis key.
pub const AXIS_COLORS: [[u8; 3]; 3] = [[200, 40, 40], [30, 140, 50], [40, 70, 200]];

/// Renders panels (each a stack of layers, later layers on top at equal depth) side by side,
/// each `size × size` pixels, all framed by the bounding square of every point. Each panel's
/// lower-left corner holds an axis key: the cloud's x, y and z directions as the view shows
/// them, each a round length long, labelled with that length and `unit`.
pub fn render(panels: &[Vec<Layer<'_>>], size: u32, view: View, unit: &str) -> Image {
    let (az, el) = (
        view.azimuth_deg.to_radians(),
        view.elevation_deg.to_radians(),
    );
    let d = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
    let right = {
        let r = [-d[1], d[0], 0.0];
        let n = (r[0] * r[0] + r[1] * r[1]).sqrt().max(1e-12);
        [r[0] / n, r[1] / n, 0.0]
    };
    let up = [
        d[1] * right[2] - d[2] * right[1],
        d[2] * right[0] - d[0] * right[2],
        d[0] * right[1] - d[1] * right[0],
    ];
    let project = |p: &[f32; 3]| {
        let p = p.map(f64::from);
        let dot = |a: [f64; 3]| a[0] * p[0] + a[1] * p[1] + a[2] * p[2];
        (dot(right), dot(up), dot(d))
    };
    let all = panels
        .iter()
        .flatten()
        .flat_map(|l| l.cloud.points.iter().map(project));
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for (x, y, z) in all {
        for (k, v) in [x, y, z].into_iter().enumerate() {
            lo[k] = lo[k].min(v);
            hi[k] = hi[k].max(v);
        }
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-9) * 1.08;
    let (cx, cy) = ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0);
    let depth_span = (hi[2] - lo[2]).max(1e-9);
    let s = size as usize;
    let gap = 4usize;
    let width = panels.len().max(1) * s + gap * panels.len().saturating_sub(1);
    let mut rgb = vec![248u8; width * s * 3];
    for (pi, panel) in panels.iter().enumerate() {
        // Splats big enough that a surface of a few thousand points reads as a surface.
        let n: usize = panel.iter().map(|l| l.cloud.len()).sum();
        let radius = (0.3 * size as f64 / (n.max(1) as f64).sqrt()).clamp(1.0, 6.0);
        let r = radius.ceil() as isize;
        let x0 = pi * (s + gap);
        if pi > 0 {
            for y in 0..s {
                for x in x0 - gap..x0 {
                    rgb[(y * width + x) * 3..][..3].copy_from_slice(&[200, 200, 200]);
                }
            }
        }
        let mut zbuf = vec![f64::NEG_INFINITY; s * s];
        for layer in panel {
            for p in &layer.cloud.points {
                let (x, y, z) = project(p);
                let px = ((x - cx) / span + 0.5) * s as f64;
                let py = (0.5 - (y - cy) / span) * s as f64;
                let t = (z - lo[2]) / depth_span;
                let shade = 0.3 + 0.9 * t;
                let color = layer.color.map(|c| (f64::from(c) * shade).min(255.0) as u8);
                for dy in -r..=r {
                    for dx in -r..=r {
                        if (dx * dx + dy * dy) as f64 > radius * radius + 0.25 {
                            continue;
                        }
                        let (ix, iy) = (px as isize + dx, py as isize + dy);
                        if ix < 0 || iy < 0 || ix >= s as isize || iy >= s as isize {
                            continue;
                        }
                        let cell = iy as usize * s + ix as usize;
                        if z >= zbuf[cell] {
                            zbuf[cell] = z;
                            rgb[(iy as usize * width + x0 + ix as usize) * 3..][..3]
                                .copy_from_slice(&color);
                        }
                    }
                }
            }
        }
    }
    let mut image = Image {
        width: width as u32,
        height: size,
        rgb,
    };
    let length = round_length(span / 5.0);
    let pixels = length / span * s as f64;
    for pi in 0..panels.len() {
        let origin = ((pi * (s + gap)) as f64 + 20.0, s as f64 - 40.0);
        for (k, color) in AXIS_COLORS.iter().enumerate() {
            let tip = (origin.0 + right[k] * pixels, origin.1 - up[k] * pixels);
            image.segment(origin, tip, *color);
            image.text(
                tip.0 as i64 + 2,
                tip.1 as i64 - 4,
                ["x", "y", "z"][k],
                1,
                *color,
            );
        }
        let label = format!("axes: {} {unit}", tick_label(length));
        image.text(
            origin.0 as i64 - 14,
            s as i64 - 12,
            &label,
            1,
            [110, 110, 110],
        );
    }
    image
}

/// The largest 1, 2 or 5 × 10ⁿ not above `x` (`x` > 0).
fn round_length(x: f64) -> f64 {
    let magnitude = 10f64.powf(x.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * magnitude)
        .find(|&v| v <= x)
        .unwrap_or(magnitude)
}

/// `v` without trailing zeros (`0.2`, `50`).
fn tick_label(v: f64) -> String {
    let text = format!("{v:.6}");
    text.trim_end_matches('0').trim_end_matches('.').to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_draws_its_glyphs_and_skips_what_falls_outside() {
        let mut image = Image::filled(40, 12, [255; 3]);
        let width = image.text(2, 2, "A1", 1, [0; 3]);
        assert_eq!(width, 16);
        let dark = |image: &Image, x0: usize, x1: usize| {
            (0..12)
                .flat_map(|y| (x0..x1).map(move |x| (y, x)))
                .filter(|&(y, x)| image.rgb[(y * 40 + x) * 3] == 0)
                .count()
        };
        // Both glyphs have ink, each inside its own 8-pixel cell; nothing right of them.
        assert!(dark(&image, 2, 10) > 5 && dark(&image, 10, 18) > 5);
        assert_eq!(dark(&image, 18, 40), 0);
        // A space draws nothing; text off the edge neither panics nor wraps.
        let mut blank = Image::filled(40, 12, [255; 3]);
        blank.text(0, 0, " ", 2, [0; 3]);
        blank.text(36, -4, "WW", 3, [0; 3]);
        assert_eq!(dark(&blank, 0, 36), 0);
    }

    #[test]
    fn every_panel_has_an_axis_key_of_a_round_length() {
        assert_eq!(round_length(0.43), 0.2);
        assert_eq!(round_length(0.5), 0.5);
        assert_eq!(round_length(93.0), 50.0);
        assert_eq!(round_length(1.7), 1.0);
        assert_eq!(tick_label(0.2), "0.2");
        assert_eq!(tick_label(50.0), "50");
        // The key is drawn over the points, in every panel's lower-left quarter.
        let cloud = PointCloud::from_points(vec![[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]);
        let layer = Layer {
            cloud: &cloud,
            color: colors::COMPLETE,
        };
        let image = render(&[vec![layer], vec![layer]], 128, View::default(), "mm");
        let width = image.width as usize;
        for panel in 0..2 {
            let x0 = panel * (128 + 4);
            let corner: Vec<[u8; 3]> = (64..128)
                .flat_map(|y| (x0..x0 + 64).map(move |x| (y, x)))
                .map(|(y, x)| {
                    let i = (y * width + x) * 3;
                    [image.rgb[i], image.rgb[i + 1], image.rgb[i + 2]]
                })
                .collect();
            for color in AXIS_COLORS {
                assert!(
                    corner.iter().filter(|&&c| c == color).count() > 10,
                    "{panel}"
                );
            }
        }
    }

    #[test]
    fn stacked_images_keep_their_pixels() {
        let solid = |width, height, v| Image {
            width,
            height,
            rgb: vec![v; (width * height * 3) as usize],
        };
        let s = Image::stack(&[solid(4, 2, 10), solid(3, 1, 20)]);
        assert_eq!((s.width, s.height), (4, 3));
        assert_eq!(s.rgb.len(), 4 * 3 * 3);
        assert!(s.rgb[..4 * 2 * 3].iter().all(|&v| v == 10));
        let last = &s.rgb[4 * 2 * 3..];
        assert!(last[..9].iter().all(|&v| v == 20));
        assert!(last[9..].iter().all(|&v| v == 248));
    }
}
