//! flowsr: streaming multi-frame video super-resolution.
//!
//! (module map below is kept true as modules land)

pub mod engine;
pub mod error;
pub mod frame;
pub mod interp;
pub mod io;
pub mod metrics;
pub mod pipeline;
pub mod window;

pub use error::{Error, Result};
pub use frame::{Chroma, Frame, FrameMeta, Limits, PixelFormat, Plane};
