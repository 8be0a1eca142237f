//! Work consecutive frames share, kept per plane from one solve to the
//! next: a frame's single-frame picture is made when it is the next
//! neighbour, and again as the current frame and as the previous one; the
//! HR warps of the pair between two frames serve the first frame's next
//! neighbour and then the second frame's previous one (the data term's
//! warp of one is the other's backward warp).
//!
//! Entries are found by what made them (the LR plane or flow, bit for
//! bit, and the output size), so a hit is the value the work would make
//! again, whatever changed in between (a scene cut, re-registration's
//! flows): the reconstruction's bits do not depend on it.

use std::sync::Arc;

use crate::flow::Flow;
use crate::frame::Plane;
use crate::warp::WarpOp;

/// What a kept value is found by: its input, compared bit for bit.
trait Key: Clone {
    fn same(&self, other: &Self) -> bool;
}

impl Key for Plane {
    fn same(&self, other: &Self) -> bool {
        (self.width(), self.height()) == (other.width(), other.height())
            && self
                .data()
                .iter()
                .zip(other.data())
                .all(|(x, y)| x.to_bits() == y.to_bits())
    }
}

impl Key for Flow {
    fn same(&self, other: &Self) -> bool {
        self.u.same(&other.u) && self.v.same(&other.v)
    }
}

/// The last few values made from an LR input, each with its input and
/// output size; the oldest goes first.
struct Recent<K, V> {
    entries: Vec<(K, (usize, usize), V)>,
    cap: usize,
}

impl<K: Key, V: Clone> Recent<K, V> {
    fn new(cap: usize) -> Self {
        Recent {
            entries: Vec::new(),
            cap,
        }
    }

    /// The value made from `key` at `size`, made by `make` unless kept.
    fn get(&mut self, key: &K, size: (usize, usize), make: impl FnOnce() -> V) -> V {
        if let Some((_, _, v)) = self
            .entries
            .iter()
            .find(|(k, s, _)| *s == size && k.same(key))
        {
            return v.clone();
        }
        let v = make();
        if self.entries.len() == self.cap {
            self.entries.remove(0);
        }
        self.entries.push((key.clone(), size, v.clone()));
        v
    }
}

/// What one plane's solves keep for the next frame's.
pub(super) struct Reuse {
    /// Single-frame pictures of the last three LR planes (a frame's
    /// window: next, current, previous).
    pictures: Recent<Plane, Arc<Plane>>,
    /// HR warps of the last four LR flows asked for: a frame's data-term
    /// and backward warps, of which the two of the pair towards its next
    /// neighbour (both directions) serve the next frame.
    warps: Recent<Flow, Arc<WarpOp>>,
}

impl Default for Reuse {
    fn default() -> Self {
        Reuse {
            pictures: Recent::new(3),
            warps: Recent::new(4),
        }
    }
}

impl Reuse {
    /// The single-frame picture of `lr` at `size`, made by `make` unless kept.
    pub(super) fn picture(
        &mut self,
        lr: &Plane,
        size: (usize, usize),
        make: impl FnOnce() -> Plane,
    ) -> Arc<Plane> {
        self.pictures.get(lr, size, || Arc::new(make()))
    }

    /// The HR warp of the LR flow `flow` at `size`, made by `make` unless kept.
    pub(super) fn warp(
        &mut self,
        flow: &Flow,
        size: (usize, usize),
        make: impl FnOnce() -> WarpOp,
    ) -> Arc<WarpOp> {
        self.warps.get(flow, size, || Arc::new(make()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kept_value_is_found_by_its_input_bits_and_size() {
        let mut r = Reuse::default();
        let a = Plane::from_fn(4, 3, |x, y| (x + 2 * y) as f32);
        let made = std::cell::Cell::new(0);
        let get = |r: &mut Reuse, p: &Plane, size| {
            r.picture(p, size, || {
                made.set(made.get() + 1);
                Plane::filled(size.0, size.1, p.get(1, 1))
            })
        };
        let first = get(&mut r, &a, (8, 6));
        let again = get(&mut r, &a.clone(), (8, 6));
        assert!(Arc::ptr_eq(&first, &again));
        // Another size, or other bits (-0 is not 0), is other work.
        get(&mut r, &a, (8, 7));
        let mut b = a.clone();
        b.set(0, 0, -0.0);
        get(&mut r, &b, (8, 6));
        assert_eq!(made.get(), 3);
        // Three are kept: a fourth pushes out the oldest.
        let c = Plane::filled(4, 3, 9.0);
        get(&mut r, &c, (8, 6));
        get(&mut r, &a, (8, 7));
        get(&mut r, &b, (8, 6));
        assert_eq!(made.get(), 4);
        get(&mut r, &a, (8, 6));
        assert_eq!(made.get(), 5);
    }
}
