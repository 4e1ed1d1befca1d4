//! Figures as the paper draws them — stacked panels over a shared time axis — written to PNG
//! and SVG with plotters, in pure Rust: text uses the embedded DejaVu Sans
//! (`assets/fonts`, Bitstream Vera licence), so no system font is needed.
//!
//! ```
//! use ipmc_paper::figure::{Figure, Panel, Series};
//! let t: Vec<f64> = (0..100).map(|k| k as f64 * 0.01).collect();
//! let y: Vec<f64> = t.iter().map(|t| t.sin()).collect();
//! let fig = Figure::new("A sine", "time (s)")
//!     .panel(Panel::new("y (mm)").series(Series::new("y", t.clone(), y)));
//! let dir = std::env::temp_dir();
//! fig.write_svg(dir.join("ipmc-figure-doc.svg"))?;
//! # Ok::<(), ipmc_paper::figure::FigureError>(())
//! ```

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// Errors writing a figure.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FigureError {
    /// The file could not be written.
    #[error("{}: {message}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// Plotting failed (e.g. a panel without data).
    #[error("figure {title:?}: {message}")]
    Draw {
        /// The figure's title.
        title: String,
        /// Why.
        message: String,
    },
}

/// The most points drawn per series: longer series are reduced to the minimum and maximum of
/// each bucket, which keeps every peak while keeping SVG files small.
pub const MAX_POINTS: usize = 4000;

/// One line in a panel.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    label: String,
    x: Vec<f64>,
    y: Vec<f64>,
    markers: bool,
}

impl Series {
    /// A labelled line through `(x[i], y[i])` (the shorter length wins).
    pub fn new(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Self {
            label: label.into(),
            x,
            y,
            markers: false,
        }
    }

    /// Draws the points as small markers instead of a line (measured estimates, e.g. an
    /// empirical frequency response).
    pub fn markers(mut self) -> Self {
        self.markers = true;
        self
    }
}

/// One panel: a y-axis label and its lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    y_label: String,
    series: Vec<Series>,
}

impl Panel {
    /// An empty panel with the y-axis label (with its unit, e.g. `"voltage (V)"`).
    pub fn new(y_label: impl Into<String>) -> Self {
        Self {
            y_label: y_label.into(),
            series: Vec::new(),
        }
    }

    /// Adds a line.
    pub fn series(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    /// The panel over `log10(x)` (the points at x ≤ 0 dropped): how a log axis is drawn.
    fn log10_x(&self) -> Self {
        Panel {
            y_label: self.y_label.clone(),
            series: self
                .series
                .iter()
                .map(|s| {
                    let (x, y) =
                        s.x.iter()
                            .zip(&s.y)
                            .filter(|(x, _)| **x > 0.0)
                            .map(|(x, y)| (x.log10(), *y))
                            .unzip();
                    Series {
                        label: s.label.clone(),
                        x,
                        y,
                        markers: s.markers,
                    }
                })
                .collect(),
        }
    }
}

/// Stacked panels sharing the x axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    title: String,
    x_label: String,
    panels: Vec<Panel>,
    log_x: bool,
}

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        // The bytes are a valid TrueType font shipped with the crate; a failure here would
        // only mean text is not drawn, never a wrong figure, so it is not an error.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../assets/fonts/DejaVuSans.ttf"),
        );
    });
}

const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

impl Figure {
    /// A figure with a title and the shared x-axis label.
    pub fn new(title: impl Into<String>, x_label: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            panels: Vec::new(),
            log_x: false,
        }
    }

    /// A logarithmic x axis (a Bode plot's frequency): the ticks are labelled with x itself,
    /// points with `x ≤ 0` are not drawn.
    pub fn log_x(mut self) -> Self {
        self.log_x = true;
        self
    }

    /// Adds a panel below the others.
    pub fn panel(mut self, p: Panel) -> Self {
        self.panels.push(p);
        self
    }

    /// Writes an SVG file, 900 px wide, 260 px per panel.
    ///
    /// # Errors
    /// [`FigureError::Draw`] for a figure without data; [`FigureError::Io`] if the file cannot
    /// be written.
    pub fn write_svg(&self, path: impl AsRef<Path>) -> Result<(), FigureError> {
        register_font();
        let path = path.as_ref();
        let size = self.size();
        {
            let root = SVGBackend::new(path, size).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(|e| self.io(path, e))?;
        }
        Ok(())
    }

    /// Writes a PNG file, 900 px wide, 260 px per panel.
    ///
    /// # Errors
    /// As [`Figure::write_svg`].
    pub fn write_png(&self, path: impl AsRef<Path>) -> Result<(), FigureError> {
        register_font();
        let path = path.as_ref();
        let (w, h) = self.size();
        let mut buffer = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(|e| self.draw_error(e))?;
        }
        let image = image::RgbImage::from_raw(w, h, buffer).ok_or_else(|| FigureError::Draw {
            title: self.title.clone(),
            message: "pixel buffer of the wrong size".into(),
        })?;
        image.save(path).map_err(|e| self.io(path, e))
    }

    fn size(&self) -> (u32, u32) {
        (900, 60 + 260 * self.panels.len().max(1) as u32)
    }

    fn io(&self, path: &Path, e: impl std::fmt::Display) -> FigureError {
        FigureError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }

    fn draw_error(&self, e: impl std::fmt::Display) -> FigureError {
        FigureError::Draw {
            title: self.title.clone(),
            message: e.to_string(),
        }
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), FigureError>
    where
        DB::ErrorType: 'static,
    {
        if self.panels.is_empty()
            || self
                .panels
                .iter()
                .any(|p| p.series.iter().all(|s| s.x.is_empty()))
        {
            return Err(self.draw_error("every panel needs data"));
        }
        // A log axis is drawn as a linear one in log10(x), labelled with x.
        let logged: Vec<Panel>;
        let panels: &[Panel] = if self.log_x {
            logged = self.panels.iter().map(Panel::log10_x).collect();
            &logged
        } else {
            &self.panels
        };
        root.fill(&WHITE).map_err(|e| self.draw_error(e))?;
        let root = root
            .titled(&self.title, ("sans-serif", 22))
            .map_err(|e| self.draw_error(e))?;
        let areas = root.split_evenly((panels.len(), 1));
        let (x_min, x_max) = bounds(panels.iter().flat_map(|p| &p.series).flat_map(|s| &s.x));
        let log_label = |v: &f64| {
            // Two significant digits: 0.032, 0.32, 3.2, 32, 320.
            let x = 10f64.powf(*v);
            if x >= 10.0 {
                format!("{x:.0}")
            } else {
                let scale = 10f64.powi(1 - x.log10().floor() as i32);
                format!("{}", (x * scale).round() / scale)
            }
        };
        for (i, (panel, area)) in panels.iter().zip(&areas).enumerate() {
            let (y_min, y_max) = bounds(panel.series.iter().flat_map(|s| &s.y));
            let pad = 0.05 * (y_max - y_min);
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .x_label_area_size(if i + 1 == self.panels.len() { 40 } else { 22 })
                .y_label_area_size(70)
                .build_cartesian_2d(x_min..x_max, (y_min - pad)..(y_max + pad))
                .map_err(|e| self.draw_error(e))?;
            let mut mesh = chart.configure_mesh();
            mesh.y_desc(panel.y_label.as_str())
                .label_style(("sans-serif", 14));
            if self.log_x {
                mesh.x_label_formatter(&log_label);
            }
            if i + 1 == self.panels.len() {
                mesh.x_desc(self.x_label.as_str());
            }
            mesh.draw().map_err(|e| self.draw_error(e))?;
            for (k, s) in panel.series.iter().enumerate() {
                self.draw_series(&mut chart, COLORS[k % COLORS.len()], s)?;
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()
                .map_err(|e| self.draw_error(e))?;
        }
        Ok(())
    }

    /// One series on `chart`: markers, points (a series of fewer than two), or a line.
    fn draw_series<DB: DrawingBackend>(
        &self,
        chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
        color: RGBColor,
        s: &Series,
    ) -> Result<(), FigureError>
    where
        DB::ErrorType: 'static,
    {
        // A series of one point (a single measurement) would be a line of zero length,
        // invisible: draw its points as markers, and the legend entry as one.
        let finite =
            s.x.iter()
                .zip(&s.y)
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .count();
        if s.markers {
            let points: Vec<(f64, f64)> = decimate(&s.x, &s.y)
                .into_iter()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            chart
                .draw_series(
                    points
                        .into_iter()
                        .map(|p| Circle::new(p, 2, color.filled())),
                )
                .map_err(|e| self.draw_error(e))?
                .label(s.label.as_str())
                .legend(move |(x, y)| Circle::new((x + 9, y), 3, color.filled()));
            return Ok(());
        }
        if finite < 2 {
            let points: Vec<(f64, f64)> =
                s.x.iter()
                    .zip(&s.y)
                    .filter(|(x, y)| x.is_finite() && y.is_finite())
                    .map(|(&x, &y)| (x, y))
                    .collect();
            chart
                .draw_series(
                    points
                        .into_iter()
                        .map(|p| Circle::new(p, 5, color.filled())),
                )
                .map_err(|e| self.draw_error(e))?
                .label(s.label.as_str())
                .legend(move |(x, y)| Circle::new((x + 9, y), 5, color.filled()));
            return Ok(());
        }
        chart
            .draw_series(LineSeries::new(decimate(&s.x, &s.y), color.stroke_width(2)))
            .map_err(|e| self.draw_error(e))?
            .label(s.label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        Ok(())
    }
}

/// The empirical response is drawn in a Bode figure only where its coherence is at least this
/// (elsewhere it is noise; the coherence panel shows every frequency).
pub const BODE_MIN_COHERENCE: f64 = 0.5;

/// A Bode figure over a log frequency axis: the empirical frequency response `frf` as markers
/// where its coherence is at least [`BODE_MIN_COHERENCE`] (magnitude in dB, phase in degrees
/// unwrapped over those frequencies), each model's response over the same grid (`(label,
/// H(f))`, e.g. from `TransferFunction::freq_response`) as a line, and the coherence below.
pub fn bode_figure(
    title: impl Into<String>,
    frf: &ipmc_ident::frf::Frf,
    models: &[(&str, &[ipmc_plant::Complex64])],
) -> Figure {
    let f = &frf.frequency_hz;
    let db = |m: &[f64]| m.iter().map(|v| 20.0 * v.log10()).collect::<Vec<f64>>();
    let kept: Vec<usize> = (0..frf.len())
        .filter(|&k| frf.coherence[k] >= BODE_MIN_COHERENCE)
        .collect();
    let fk: Vec<f64> = kept.iter().map(|&k| f[k]).collect();
    let hk: Vec<ipmc_plant::Complex64> = kept.iter().map(|&k| frf.response[k]).collect();
    let (mk, pk) = ipmc_ident::frf::bode(&hk);
    let label = format!("empirical (Welch, γ² ≥ {BODE_MIN_COHERENCE})");
    let mut mag = Panel::new("magnitude (dB)")
        .series(Series::new(label.clone(), fk.clone(), db(&mk)).markers());
    let mut phase = Panel::new("phase (deg)").series(Series::new(label, fk, pk.clone()).markers());
    for (label, h) in models {
        let (m, p) = ipmc_ident::frf::bode(h);
        // The model's phase is unwrapped on its own: shift it by whole turns to start near
        // the estimate's.
        let turns = match (kept.first(), pk.first()) {
            (Some(&k), Some(b)) => ((b - p[k]) / 360.0).round() * 360.0,
            _ => 0.0,
        };
        mag = mag.series(Series::new(*label, f.clone(), db(&m)));
        phase = phase.series(Series::new(
            *label,
            f.clone(),
            p.iter().map(|v| v + turns).collect(),
        ));
    }
    Figure::new(title, "frequency (Hz)")
        .log_x()
        .panel(mag)
        .panel(phase)
        .panel(Panel::new("coherence γ²").series(Series::new(
            format!("γ² ({} averages)", frf.n_averages),
            f.clone(),
            frf.coherence.clone(),
        )))
}

/// Finite min and max (a flat or empty range widened to a unit span).
fn bounds<'a>(values: impl Iterator<Item = &'a f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    if !(lo.is_finite() && hi.is_finite()) {
        (0.0, 1.0)
    } else if hi - lo <= f64::EPSILON * lo.abs().max(1.0) {
        (lo - 0.5, hi + 0.5)
    } else {
        (lo, hi)
    }
}

/// At most [`MAX_POINTS`] points: the minimum and maximum of each bucket, in time order.
fn decimate(x: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
    let n = x.len().min(y.len());
    if n <= MAX_POINTS {
        return (0..n).map(|i| (x[i], y[i])).collect();
    }
    let buckets = MAX_POINTS / 2;
    let mut out = Vec::with_capacity(MAX_POINTS);
    for b in 0..buckets {
        let (start, end) = (
            b * n / buckets,
            ((b + 1) * n / buckets).max(b * n / buckets + 1),
        );
        let (mut lo, mut hi) = (start, start);
        for i in start..end.min(n) {
            if y[i] < y[lo] {
                lo = i;
            }
            if y[i] > y[hi] {
                hi = i;
            }
        }
        let (a, c) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push((x[a], y[a]));
        if c != a {
            out.push((x[c], y[c]));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figure() -> Figure {
        let t: Vec<f64> = (0..20_000).map(|k| k as f64 * 1e-3).collect();
        let y: Vec<f64> = t.iter().map(|t| (6.0 * t).sin()).collect();
        Figure::new("test", "time (s)")
            .panel(Panel::new("displacement (mm)").series(Series::new("y", t.clone(), y.clone())))
            .panel(Panel::new("voltage (V)").series(Series::new("u", t, y)))
    }

    #[test]
    fn writes_png_and_svg() {
        let dir = std::env::temp_dir().join(format!("ipmc-figure-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        figure().write_png(dir.join("f.png")).unwrap();
        figure().write_svg(dir.join("f.svg")).unwrap();
        let png = std::fs::read(dir.join("f.png")).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let svg = std::fs::read_to_string(dir.join("f.svg")).unwrap();
        assert!(svg.contains("<svg") && svg.contains("voltage (V)") && svg.contains("time (s)"));
    }

    #[test]
    fn log_x_with_markers_writes_both_formats() {
        let f: Vec<f64> = (1..200).map(|k| 0.01 * k as f64).collect();
        let mag: Vec<f64> = f.iter().map(|f| -20.0 * (1.0 + f * f).log10()).collect();
        let fig = Figure::new("bode", "frequency (Hz)")
            .log_x()
            .panel(
                Panel::new("magnitude (dB)")
                    .series(Series::new("estimate", f.clone(), mag.clone()).markers())
                    .series(Series::new("model", f.clone(), mag)),
            )
            // 0 Hz cannot be drawn on a log axis: left out, not an error.
            .panel(Panel::new("coherence").series(Series::new(
                "γ²",
                vec![0.0, 1.0],
                vec![1.0, 1.0],
            )));
        let dir = std::env::temp_dir().join(format!("ipmc-figure-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        fig.write_png(dir.join("b.png")).unwrap();
        fig.write_svg(dir.join("b.svg")).unwrap();
        let svg = std::fs::read_to_string(dir.join("b.svg")).unwrap();
        assert!(svg.contains("frequency (Hz)") && svg.contains("<circle"));
        // Ticks are labelled in Hz, not in log10(Hz): 0.1 and 1 are among them.
        assert!(svg.contains("\n0.1\n") && svg.contains("\n1\n"), "ticks");
    }

    #[test]
    fn decimation_keeps_the_peaks() {
        let x: Vec<f64> = (0..100_000).map(|k| k as f64).collect();
        let mut y = vec![0.0; 100_000];
        y[54_321] = 7.0;
        let d = decimate(&x, &y);
        assert!(d.len() <= MAX_POINTS);
        assert!(d.iter().any(|p| (p.1 - 7.0).abs() < 1e-12));
    }

    #[test]
    fn errors_name_the_problem() {
        let empty = Figure::new("empty", "t");
        assert!(matches!(
            empty.write_svg("/tmp/never.svg"),
            Err(FigureError::Draw { .. })
        ));
        let bad = figure().write_png("/nonexistent/dir/f.png");
        assert!(matches!(bad, Err(FigureError::Io { .. })));
    }
}
