//! Dense Inverse Search (placeholder until the DIS solver lands).

use super::Flow;
use crate::frame::Plane;

/// DIS parameters.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Params {}

/// Flow from `a` to `b`.
pub fn flow(a: &Plane, b: &Plane, _p: &Params, init: Option<&Flow>) -> Flow {
    let _ = b;
    init.cloned()
        .unwrap_or_else(|| Flow::zero(a.width(), a.height()))
}
