//! The filter sets built into the binary, trained by `flowsr train` on
//! `shared/data/train` (the command for each is in the README, "Learned
//! filters"); `--filters FILE` loads any other.

use std::sync::Arc;

use super::{Filters, Stage, format};
use crate::error::{Error, Result};
use crate::observe::Blur;

/// (scale, model, the file's bytes).
const SETS: &[(usize, Blur, &[u8])] = &[
    (2, Blur::Bicubic, include_bytes!("sets/x2_bi.lf")),
    (3, Blur::Bicubic, include_bytes!("sets/x3_bi.lf")),
    (4, Blur::Bicubic, include_bytes!("sets/x4_bi.lf")),
    (2, Blur::None, include_bytes!("sets/x2_dec.lf")),
];

/// The (scale, model) of every built-in set.
pub fn list() -> impl Iterator<Item = (usize, Blur)> {
    SETS.iter().map(|(s, b, _)| (*s, *b))
}

/// The built-in set for `scale` under `blur` at `stage`.
pub fn builtin(scale: usize, blur: Blur, stage: Stage) -> Result<Arc<Filters>> {
    let found = SETS.iter().find(|(s, b, _)| *s == scale && *b == blur);
    match (found, stage) {
        (Some((_, _, bytes)), Stage::Interp) => Ok(Arc::new(format::decode(bytes)?)),
        _ => Err(Error::InvalidArgument(format!(
            "no built-in learned filters for x{scale} under --blur {blur} (built in: {}); \
             train a set with `flowsr train` and give it with --filters",
            available()
        ))),
    }
}

/// The built-in sets, as `x2 bicubic, ...`.
pub fn available() -> String {
    let v: Vec<String> = list().map(|(s, b)| format!("x{s} {b}")).collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}
