//! Progress bars on stderr.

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
