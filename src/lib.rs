//! flowsr: streaming multi-frame video super-resolution.
//!
//! Frames flow from a [`io::Source`] through the [`engine::Engine`] (a
//! push/pop/flush state machine over a three-frame [`window::Window`]) to an
//! [`io::Sink`]; [`pipeline`] runs the three on threads joined by bounded
//! channels. The engine knows nothing of threads or files, so it can be used
//! and tested as a library.
//!
//! # Module map
//!
//! | module | owns |
//! | --- | --- |
//! | [`frame`] | `Plane<T>`, `Frame`, `PixelFormat`, `FrameMeta`, size limits |
//! | [`error`] | the typed error every module returns |
//! | [`io`] | `Source`/`Sink` traits, picking one by path, the no-overwrite check |
//! | [`io::trim`] | part of a stream: a start and a frame count |
//! | [`io::shards`] | indexing an input for a shard plan; joining shard outputs without re-encoding |
//! | [`io::y4m`] | YUV4MPEG2 parsing and writing (files, stdin/stdout) |
//! | [`io::image`] | still images and `%05d` image sequences (PNG/JPEG in, PNG out) |
//! | [`io::color`] | RGB <-> YUV (BT.601/709, full/limited) for the image formats |
//! | `io::ffmpeg` | video files through FFmpeg (feature `ffmpeg`): decode, encode, stream copy |
//! | [`interp`] | single-frame interpolators: nearest, bilinear, bicubic, Lanczos-3, NEDI, on the centred or decimation grid |
//! | [`flow`] | optical flow: variational (Brox/Liu), DIS, block matching, Lucas-Kanade, Horn-Schunck, Fourier registration, parametric global motion; pyramids, forward-backward confidence |
//! | [`warp`] | HR backward warping as a linear operator with its adjoint; flow upscaling |
//! | [`observe`] | the observation model (bicubic, Gaussian, box, decimation), its adjoint and PSF |
//! | [`ops`] | plane operations shared by the above: kernels, resampling tables, blur, gradients, sampling, warps |
//! | [`reconstruct`] | multi-frame SR: motion (flows, confidences, cuts, re-registration), assembly of each plane's problem, the checks of the prior and the neighbours against the frame's own samples, fusion, the IRLS-CG solver (data, TV, dynamic prior), Wiener/median post-steps |
//! | [`merge`] | the real-time tier: one-pass kernel-regression merge of the window (footprints from the local structure, residuals against the interpolated HR base, the dynamic prior), a fixed Wiener restoration de-ringed under the bicubic model |
//! | [`learned`] | learned hashed filters (RAISR): the structure-tensor hash, least-squares training per key and phase, the versioned filter file, the built-in sets, `--interp learned` |
//! | [`window`] | the previous/current/next window state machine, repeated frames |
//! | [`strategy`] | the `Reconstruct` trait (how a window becomes an HR frame) and `SingleFrame` |
//! | [`presets`] | every preset and tuned constant, with the measurement that chose it |
//! | [`engine`] | `Config` (validated) and `Engine`: frame checks, push/pop/flush, `process` |
//! | [`eval`] | the EVAL.md protocol: degrade, upscale with each method, score; the toolbox sweep |
//! | [`pipeline`] | reader / processing / writer threads, bounded channels, errors |
//! | [`shard`] | scale-out: a plan of shards (owned and read frame ranges, keyframe cuts) saved as JSON, the sink that keeps a shard's own frames |
//! | [`metrics`] | PSNR and SSIM per plane, mean over frames |
//!
//! Dependencies run one way: `engine` uses `presets`, `strategy`,
//! `reconstruct`, `merge` (which uses `flow`, `observe` and `ops`) and
//! `learned` (which uses `interp`, `observe` and `ops`); `reconstruct` uses `strategy`, `flow`, `observe`, `warp`
//! and `ops`; `ops` uses only `frame`. The binary (`src/bin/flowsr/`,
//! feature `cli`) is apart: `args.rs`, one file per command, `progress.rs`.
//! Features: `cli` (default; clap, indicatif, signal-hook), `ffmpeg`
//! (video files), `unstable` (test helpers: `interp::reference`,
//! `flow::synth`). Warnings go to the `log` facade; the library never
//! prints.
//!
//! # Example
//!
//! ```
//! use flowsr::engine::{Config, Engine, Preset};
//! use flowsr::window::Pop;
//! use flowsr::{Chroma, Frame, FrameMeta, PixelFormat};
//!
//! let cfg = Config::new(2).with_preset(Preset::Balanced);
//! let mut engine = cfg.engine()?;
//! let fmt = PixelFormat::new(Chroma::C420, 8)?;
//! engine.push(Frame::new(fmt, 16, 16, FrameMeta::default()))?;
//! engine.flush();
//! let Pop::Ready(hr) = engine.pop()? else { panic!() };
//! assert_eq!((hr.width, hr.height), (32, 32));
//! # Ok::<(), flowsr::Error>(())
//! ```

pub mod engine;
pub mod error;
pub mod eval;
pub mod flow;
pub mod frame;
pub mod interp;
pub mod io;
pub mod learned;
pub mod merge;
pub mod metrics;
pub mod observe;
pub mod ops;
pub mod pipeline;
pub mod presets;
pub mod reconstruct;
pub mod shard;
pub mod strategy;
pub mod warp;
pub mod window;

pub use error::{ConfigError, Error, Result};
pub use frame::{Chroma, Frame, FrameMeta, Limits, PixelFormat, Plane};
