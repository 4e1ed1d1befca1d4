//! Progress bars on stderr.

use ipmc::control::Controller;

/// A progress bar on stderr for a loop of `len` steps (hidden when stderr is not a terminal).
pub(crate) fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(len),
        indicatif::ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
        "ipmc {what}: [{{bar:30}}] {{pos}}/{{len}} ({{elapsed}}, about {{eta}} left)"
    )) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// A controller that advances a progress bar every 256 samples.
pub(crate) struct WithProgress<'a> {
    pub(crate) inner: &'a mut dyn Controller,
    pub(crate) bar: indicatif::ProgressBar,
    pub(crate) n: u64,
}

impl Controller for WithProgress<'_> {
    fn update(&mut self, r: f64, y: f64) -> f64 {
        self.n += 1;
        if self.n.is_multiple_of(256) {
            self.bar.set_position(self.n);
        }
        self.inner.update(r, y)
    }

    fn reset(&mut self) {
        self.n = 0;
        self.inner.reset();
    }

    fn parameters(&self) -> &[f64] {
        self.inner.parameters()
    }
}
