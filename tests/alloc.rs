//! Steady states that allocate no plane, counted by a global allocator
//! that wraps the system one (this test binary's own; the library sets
//! none):
//! - the solver: every buffer of a solve is made before its first
//!   iteration, so the number of large allocations does not depend on how
//!   many reweightings and CG steps it runs;
//! - the real-time tier: once its window is full, a frame allocates none
//!   of its working planes, and none for its output when the caller gives
//!   the frames it is done with back (`Engine::recycle`, as the pipeline's
//!   writer does);
//! - the pipeline around it: the reader reads into the input frames the
//!   engine is done with (`Engine::spent`), so file to file a frame
//!   allocates no plane at all.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use flowsr::engine::{Config, Engine, Preset};
use flowsr::io::Sink;
use flowsr::io::y4m::Y4mReader;
use flowsr::observe::{Blur, Observation};
use flowsr::pipeline::{self, Options};
use flowsr::reconstruct::solver::{Observed, Prior, Problem, Settings};
use flowsr::warp::WarpOp;
use flowsr::window::Pop;
use flowsr::{Frame, Limits, Plane};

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

/// The count is the process's: the tests take turns.
static TURN: Mutex<()> = Mutex::new(());

/// The large allocations `f` makes.
fn large_allocs<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = LARGE_ALLOCS.load(Ordering::Relaxed);
    let r = f();
    (r, LARGE_ALLOCS.load(Ordering::Relaxed) - before)
}

/// One thread, so rayon's splitting (and each worker's buffers) is the
/// same in every run.
fn one_thread() -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
}

#[test]
fn iterations_allocate_no_planes() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let (hw, hh) = (96, 64);
    let truth = Plane::from_fn(hw, hh, |x, y| ((x * 7 + y * 13) % 31) as f32 * 8.0);
    let obs = Observation::new(hw, hh, 2, Blur::Bicubic);
    let flow = flowsr::flow::Flow::constant(hw, hh, 0.7, -0.4);
    let warp = WarpOp::new(&flow, hw, hh);
    let y0 = obs.degrade(&truth);
    let y1 = obs.degrade(&warp.apply(&truth));
    let lr = obs.lr_size();
    // The commuted CG steps' sampling warp of the neighbour.
    let other = WarpOp::sampling(
        &flowsr::flow::Flow::constant(lr.0, lr.1, 0.7, -0.4),
        hw,
        hh,
        2,
    );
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
        sampled: vec![None, Some(&other)],
    };
    let x0 = Plane::filled(hw, hh, 100.0);
    let count = |outer: usize, cg: usize, commute: bool| {
        let s = Settings {
            outer,
            cg,
            tv: 0.5,
            tv_eps: 1.0,
            robust: 6.0,
            commute,
        };
        let start = x0.clone();
        one_thread().install(|| {
            let (x, n) = large_allocs(|| problem.solve(start, &s));
            assert!(x.data().iter().all(|v| v.is_finite()));
            n
        })
    };
    for commute in [false, true] {
        let short = count(1, 1, commute);
        assert!(short > 0, "the solve's buffers are counted");
        assert_eq!(
            count(3, 6, commute),
            short,
            "more iterations, more plane allocations (commuted: {commute})"
        );
    }
}

#[test]
fn the_real_time_tier_allocates_no_plane_per_frame() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    // The sample's frames (176x144: a luma plane is 99 KiB, a chroma one
    // 25 KiB, the HR luma 396 KiB), made before the count.
    let frames: Vec<_> = (0..14)
        .map(|k| common::sample_frame(k, k as u64, |_, x| x))
        .collect();
    let cfg = Config::new(2).with_preset(Preset::Realtime);
    let per_frame: Vec<usize> = one_thread().install(|| {
        let mut e = Engine::new(cfg.strategy().unwrap());
        frames
            .into_iter()
            .map(|f| {
                let ((), n) = large_allocs(|| {
                    e.push(f).unwrap();
                    while let Pop::Ready(out) = e.pop().unwrap() {
                        // Written, and handed back.
                        e.recycle(out);
                    }
                });
                n
            })
            .collect()
    });
    // The first frames make the buffers (each output lags its input by
    // the two frames the window looks ahead).
    assert!(per_frame[..4].iter().sum::<usize>() > 0, "{per_frame:?}");
    assert!(per_frame[5..].iter().all(|&n| n == 0), "{per_frame:?}");
}

#[test]
fn the_pipeline_allocates_no_plane_per_frame() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    /// A sink that keeps nothing.
    struct Null;
    impl Sink for Null {
        fn write_frame(&mut self, _: &Frame) -> flowsr::Result<()> {
            Ok(())
        }
        fn finish(&mut self) -> flowsr::Result<()> {
            Ok(())
        }
    }
    let path = common::sample_path();
    let source = Y4mReader::open(path.to_str().unwrap(), Limits::default()).unwrap();
    let engine = Engine::new(
        Config::new(2)
            .with_preset(Preset::Realtime)
            .strategy()
            .unwrap(),
    );
    let opts = Options {
        pool: Some(std::sync::Arc::new(one_thread())),
        ..Options::default()
    };
    // The count when each frame is written: reader, processing and writer
    // threads all allocate through the one allocator.
    let mut at = Vec::new();
    let out = pipeline::run(Box::new(source), Box::new(Null), engine, opts, &mut |_| {
        at.push(LARGE_ALLOCS.load(Ordering::Relaxed))
    });
    out.into_result().unwrap();
    assert_eq!(at.len(), 30);
    let per_frame: Vec<usize> = at.windows(2).map(|w| w[1] - w[0]).collect();
    // The first frames make the buffers and the frames in flight (the
    // channels, the window). After them a frame is read into a spent one
    // whenever one is back in time: now and then the reader runs ahead and
    // makes one more (three planes), then no more. Without the recycling
    // each frame made six planes (three in, three out).
    assert!(per_frame[..10].iter().sum::<usize>() > 0, "{per_frame:?}");
    let later: usize = per_frame[9..].iter().sum();
    assert!(
        later <= 9,
        "{later} large allocations in 20 frames: {per_frame:?}"
    );
}
