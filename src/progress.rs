//! Progress bars on long work: quiet under `--quiet` or when stderr is not a terminal.

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;

pub struct Progress {
    enabled: bool,
    /// `--quiet`: no stage lines either.
    pub quiet: bool,
}

impl Progress {
    pub fn new(quiet: bool) -> Self {
        Progress {
            enabled: !quiet && std::io::stderr().is_terminal(),
            quiet,
        }
    }

    /// A bar over `total` bytes; with `total` 0 (a pipe's, whose length is not known) a
    /// spinner with the bytes read so far, never a bar reading 5 MiB/0 B.
    pub fn bytes(&self, total: u64, label: &str) -> ProgressBar {
        self.bar(
            total,
            label,
            "{prefix:>12} {spinner} {bytes} {bytes_per_sec} {elapsed}",
            "{prefix:>12} [{bar:30}] {bytes}/{total_bytes} {bytes_per_sec} {eta}",
        )
    }

    /// A bar over `total` steps; with `total` 0 (a count not known up front, such as the
    /// calibration's simulations and steps) a spinner with the stage and the time spent, never
    /// a full bar reading 0/0.
    pub fn steps(&self, total: u64, label: &str) -> ProgressBar {
        self.bar(
            total,
            label,
            "{prefix:>12} {spinner} {elapsed} {msg}",
            "{prefix:>12} [{bar:30}] {pos}/{len} {msg}",
        )
    }

    /// A bar over `total` drawn by `counted`, or a spinner drawn by `uncounted` where the
    /// total is not known (0); hidden where progress is off.
    fn bar(&self, total: u64, label: &str, uncounted: &str, counted: &str) -> ProgressBar {
        if !self.enabled {
            return ProgressBar::hidden();
        }
        let (bar, template) = if total == 0 {
            let bar = ProgressBar::new_spinner();
            bar.enable_steady_tick(std::time::Duration::from_millis(120));
            (bar, uncounted)
        } else {
            (ProgressBar::new(total), counted)
        };
        bar.set_style(
            ProgressStyle::with_template(template)
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_prefix(label.to_string());
        bar
    }
}
