//! Progress on stderr: a bar with an ETA when the frame count is known, a
//! spinner otherwise; nothing when stderr is not a terminal or with `-q`.

use std::io::IsTerminal;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle};

use flowsr::io::StreamInfo;

pub fn make_progress(quiet: bool, info: &StreamInfo) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    // Frames per second to one decimal (indicatif's {per_sec} shows four).
    let fps = |state: &ProgressState, w: &mut dyn std::fmt::Write| {
        let _ = write!(w, "{:.1} fps", state.per_sec());
    };
    let bar = match info.frame_count {
        Some(n) => ProgressBar::with_draw_target(Some(n), ProgressDrawTarget::stderr()).with_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} frames  {fps}  ETA {eta}")
                .map(|s| s.with_key("fps", fps))
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        ),
        None => ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr()).with_style(
            ProgressStyle::with_template("{spinner} {pos} frames  {fps}  {elapsed}")
                .map(|s| s.with_key("fps", fps))
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        ),
    };
    bar.enable_steady_tick(Duration::from_millis(250));
    bar
}
