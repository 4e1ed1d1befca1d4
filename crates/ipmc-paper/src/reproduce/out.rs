//! Where a reproduction writes: figures (PNG + SVG), CSV data and the report.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use ipmc_control::closed_loop::Trace;

use crate::figure::{Figure, Panel, Series};
use crate::{Error, Result};

pub(super) struct Out {
    pub(super) dir: PathBuf,
    pub(super) files: Vec<PathBuf>,
}

impl Out {
    pub(super) fn figure(&mut self, stem: &str, fig: &Figure) -> Result<()> {
        let png = self.dir.join("figures").join(format!("{stem}.png"));
        let svg = self.dir.join("figures").join(format!("{stem}.svg"));
        fig.write_png(&png)?;
        fig.write_svg(&svg)?;
        self.files.push(png);
        self.files.push(svg);
        Ok(())
    }

    /// Writes `columns` (name, values; equal lengths) as `data/{stem}.csv`.
    pub(super) fn csv(&mut self, stem: &str, columns: &[(&str, &[f64])]) -> Result<()> {
        let path = self.dir.join("data").join(format!("{stem}.csv"));
        let mut text = String::new();
        let names: Vec<&str> = columns.iter().map(|c| c.0).collect();
        text.push_str(&names.join(","));
        text.push('\n');
        let n = columns.iter().map(|c| c.1.len()).min().unwrap_or(0);
        for i in 0..n {
            for (j, c) in columns.iter().enumerate() {
                if j > 0 {
                    text.push(',');
                }
                let v = c.1[i];
                if v.is_finite() {
                    let _ = write!(text, "{v}");
                }
            }
            text.push('\n');
        }
        write_file(&path, &text)?;
        self.files.push(path);
        Ok(())
    }

    /// A closed-loop trace as the paper draws it (displacement, error, voltage) + its CSV.
    pub(super) fn trace(
        &mut self,
        stem: &str,
        title: &str,
        trace: &Trace,
        measured: Option<&[f64]>,
    ) -> Result<()> {
        let tip = trace.y.clone();
        let mut disp = Panel::new("displacement (mm)")
            .series(Series::new("tip", trace.t_s.clone(), tip.clone()))
            .series(Series::new("r", trace.t_s.clone(), trace.r.clone()));
        if let Some(m) = measured {
            disp = disp.series(Series::new("measured", trace.t_s.clone(), m.to_vec()));
        }
        let fig = Figure::new(title, "time (s)")
            .panel(disp)
            .panel(Panel::new("error r − tip (mm)").series(Series::new(
                "e",
                trace.t_s.clone(),
                trace.e.clone(),
            )))
            .panel(Panel::new("applied voltage (V)").series(Series::new(
                "u",
                trace.t_s.clone(),
                trace.u.clone(),
            )));
        self.figure(stem, &fig)?;
        // Data every 10th sample (10 ms): the figures' resolution, a tenth of the size.
        let every = |v: &[f64]| v.iter().step_by(10).copied().collect::<Vec<f64>>();
        let (t, r, e, u) = (
            every(&trace.t_s),
            every(&trace.r),
            every(&trace.e),
            every(&trace.u),
        );
        let tip = every(&tip);
        let m = measured.map(every);
        let mut cols: Vec<(&str, &[f64])> = vec![
            ("t_s", &t),
            ("r_mm", &r),
            ("tip_mm", &tip),
            ("e_mm", &e),
            ("u_v", &u),
        ];
        if let Some(m) = &m {
            cols.push(("measured_mm", m));
        }
        self.csv(stem, &cols)
    }
}

pub(super) fn write_file(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::Io {
        path: path.to_path_buf(),
        source: e.into(),
    })
}
