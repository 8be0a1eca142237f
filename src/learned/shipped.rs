//! The filter sets built into the binary, trained by `flowsr train` on
//! `shared/data/train` (the command for each is in the README, "Learned
//! filters"); `--filters FILE` loads any other.

use std::sync::Arc;

use super::{Filters, Stage, format};
use crate::error::{Error, Result};
use crate::observe::Blur;
use crate::presets::Preset;

/// (scale, model, stage, the file's bytes).
const SETS: &[(usize, Blur, Stage, &[u8])] = &[
    (
        2,
        Blur::Bicubic,
        Stage::Interp,
        include_bytes!("sets/x2_bi.lf"),
    ),
    (
        3,
        Blur::Bicubic,
        Stage::Interp,
        include_bytes!("sets/x3_bi.lf"),
    ),
    (
        4,
        Blur::Bicubic,
        Stage::Interp,
        include_bytes!("sets/x4_bi.lf"),
    ),
    (
        2,
        Blur::None,
        Stage::Interp,
        include_bytes!("sets/x2_dec.lf"),
    ),
    // Refinements, one per preset (each measured better on its own
    // preset than the others' sets: README, "Learned refinement").
    (
        2,
        Blur::Bicubic,
        Stage::Refine(Some(Preset::Fast)),
        include_bytes!("sets/x2_bi_fast.lf"),
    ),
    (
        2,
        Blur::Bicubic,
        Stage::Refine(Some(Preset::Balanced)),
        include_bytes!("sets/x2_bi_balanced.lf"),
    ),
    (
        2,
        Blur::Bicubic,
        Stage::Refine(Some(Preset::Quality)),
        include_bytes!("sets/x2_bi_quality.lf"),
    ),
    (
        2,
        Blur::None,
        Stage::Refine(Some(Preset::Fast)),
        include_bytes!("sets/x2_dec_fast.lf"),
    ),
    (
        4,
        Blur::Bicubic,
        Stage::Refine(Some(Preset::Quality)),
        include_bytes!("sets/x4_bi_quality.lf"),
    ),
];

/// The (scale, model, stage) of every built-in set.
pub fn list() -> impl Iterator<Item = (usize, Blur, Stage)> {
    SETS.iter().map(|(s, b, st, _)| (*s, *b, *st))
}

/// The built-in set for `scale` under `blur` at `stage`: for a
/// refinement, the set trained on that preset if there is one, else one
/// trained on several, else the one trained on fast, else the one trained
/// on quality (x4: fast and balanced take quality's), each of which
/// measured better than none on every clip (README, "Learned
/// refinement"). The real-time tier takes none but its own: fast's set
/// lost 1.5 dB on a tuning clip there.
pub fn builtin(scale: usize, blur: Blur, stage: Stage) -> Result<Arc<Filters>> {
    match find(scale, blur, stage) {
        Some(bytes) => Ok(Arc::new(format::decode(bytes)?)),
        None => Err(Error::InvalidArgument(format!(
            "no built-in learned filters for x{scale} under --blur {blur} at stage {} \
             (built in: {}); train a set with `flowsr train{}` and give it with --filters",
            stage.name(),
            available(),
            match stage {
                Stage::Refine(Some(p)) => format!(" --refine {}", p.name()),
                Stage::Refine(None) => " --refine PRESET".into(),
                _ => String::new(),
            }
        ))),
    }
}

/// True if [`builtin`] has a set for `scale` under `blur` at `stage`.
pub fn has(scale: usize, blur: Blur, stage: Stage) -> bool {
    find(scale, blur, stage).is_some()
}

fn find(scale: usize, blur: Blur, stage: Stage) -> Option<&'static [u8]> {
    let of = |want: Stage| {
        SETS.iter()
            .find(|(s, b, st, _)| *s == scale && *b == blur && *st == want)
            .map(|(_, _, _, bytes)| *bytes)
    };
    of(stage).or_else(|| match stage {
        Stage::Refine(Some(Preset::Realtime)) => of(Stage::Refine(None)),
        Stage::Refine(Some(_)) => of(Stage::Refine(None))
            .or_else(|| of(Stage::Refine(Some(Preset::Fast))))
            .or_else(|| of(Stage::Refine(Some(Preset::Quality)))),
        _ => None,
    })
}

/// The built-in sets, as `x2 bicubic interp, ...`.
pub fn available() -> String {
    let v: Vec<String> = list()
        .map(|(s, b, st)| format!("x{s} {b} {}", st.name()))
        .collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}
