//! Progress bars for long loops (hidden automatically when stderr is not a terminal).

use indicatif::{ProgressBar, ProgressStyle};
use ptrank_core::{Control, Observer, Progress};

/// An [`Observer`] drawing an indicatif bar with the reported values.
pub struct BarObserver {
    bar: ProgressBar,
}

impl BarObserver {
    /// A bar titled `label`.
    pub fn new(label: &str, total: usize) -> Self {
        let bar = ProgressBar::new(total as u64);
        if let Ok(style) = ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed})") {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_prefix(label.to_string());
        Self { bar }
    }
}

impl Observer for BarObserver {
    fn observe(&mut self, p: &Progress<'_>) -> Control {
        self.bar.set_length(p.total as u64);
        self.bar.set_position(p.iteration as u64);
        let msg: Vec<String> = p.values.iter().map(|(k, v)| format!("{k} {v:.3}")).collect();
        self.bar.set_message(msg.join(" "));
        Control::Continue
    }

    fn finish(&mut self, summary: &str) {
        self.bar.finish_and_clear();
        eprintln!("{summary}");
    }
}
