//! The solver's steady state allocates no plane: every buffer of a solve
//! is made before its first iteration, so the number of large allocations
//! does not depend on how many reweightings and CG steps it runs. Counted
//! by a global allocator that wraps the system one (this test binary's
//! own; the library sets none).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use flowsr::Plane;
use flowsr::observe::{Blur, Observation};
use flowsr::reconstruct::solver::{Observed, Prior, Problem, Settings};
use flowsr::warp::WarpOp;

/// Allocations of at least this many bytes count: a plane of the test's
/// size is 24 KiB; rayon's bookkeeping and the reductions' partial sums
/// are far smaller.
const LARGE: usize = 16 * 1024;

struct Counting;

static LARGE_ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() >= LARGE {
            LARGE_ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() >= LARGE {
            LARGE_ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size >= LARGE {
            LARGE_ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

#[test]
fn iterations_allocate_no_planes() {
    let (hw, hh) = (96, 64);
    let truth = Plane::from_fn(hw, hh, |x, y| ((x * 7 + y * 13) % 31) as f32 * 8.0);
    let obs = Observation::new(hw, hh, 2, Blur::Bicubic);
    let flow = flowsr::flow::Flow::constant(hw, hh, 0.7, -0.4);
    let warp = WarpOp::new(&flow, hw, hh);
    let y0 = obs.degrade(&truth);
    let y1 = obs.degrade(&warp.apply(&truth));
    let lr = obs.lr_size();
    let problem = Problem {
        obs: &obs,
        frames: vec![
            Observed {
                y: &y0,
                warp: None,
                confidence: Plane::filled(lr.0, lr.1, 1.0),
            },
            Observed {
                y: &y1,
                warp: Some(&warp),
                confidence: Plane::filled(lr.0, lr.1, 0.8),
            },
        ],
        priors: vec![Prior {
            x: truth.clone(),
            weight: Plane::filled(hw, hh, 0.05),
        }],
    };
    let x0 = Plane::filled(hw, hh, 100.0);
    let count = |outer: usize, cg: usize| {
        let s = Settings {
            outer,
            cg,
            tv: 0.5,
            tv_eps: 1.0,
            robust: 6.0,
        };
        let start = x0.clone();
        // One thread, so rayon's splitting is the same in every run.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        pool.install(|| {
            let before = LARGE_ALLOCS.load(Ordering::Relaxed);
            let x = problem.solve(start, &s);
            let n = LARGE_ALLOCS.load(Ordering::Relaxed) - before;
            assert!(x.data().iter().all(|v| v.is_finite()));
            n
        })
    };
    let short = count(1, 1);
    assert!(short > 0, "the solve's buffers are counted");
    assert_eq!(
        count(3, 6),
        short,
        "more iterations, more plane allocations"
    );
}
