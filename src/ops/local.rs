//! Per-worker buffers kept from frame to frame.
//!
//! A kernel whose rows need scratch memory keeps it in a `thread_local!`
//! `Cell` and reaches it through [`with`]: each rayon worker then reuses
//! its own buffers frame after frame instead of allocating them per
//! parallel task.

use std::cell::Cell;
use std::thread::LocalKey;

/// `f` with this thread's buffers in `key`, taken out for the call and put
/// back after it. Taken, not borrowed: work this thread runs while it
/// waits inside `f` (a parallel loop's other jobs) finds no buffers there
/// and makes its own, which are dropped when `f`'s are put back.
pub fn with<T: Default, R>(key: &'static LocalKey<Cell<T>>, f: impl FnOnce(&mut T) -> R) -> R {
    let mut buffers = key.take();
    let r = f(&mut buffers);
    key.set(buffers);
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    thread_local! {
        static KEPT: Cell<Vec<u32>> = Cell::default();
    }

    #[test]
    fn buffers_are_kept_and_a_nested_call_gets_its_own() {
        with(&KEPT, |v| v.extend([1, 2, 3]));
        let inner = with(&KEPT, |v| {
            assert_eq!(v, &[1, 2, 3], "kept from the last call");
            v.push(4);
            // A call inside finds none, and its own are not kept.
            with(&KEPT, |w| {
                assert!(w.is_empty());
                w.push(9);
                w.len()
            })
        });
        assert_eq!(inner, 1);
        with(&KEPT, |v| assert_eq!(v, &[1, 2, 3, 4]));
    }
}
