//! Plane operations: the kernels, resamplers, blurs, derivatives and
//! samplers that [`crate::flow`], [`crate::observe`], [`crate::interp`],
//! [`crate::warp`] and [`crate::reconstruct`] share, each implemented once.
//!
//! | file | holds |
//! | --- | --- |
//! | [`kernel`] | 1-D kernels by distance: Keys cubic (`keys`, and `keys4`, its four `f32` taps at a fraction), Lanczos, triangle and `linear2` taps, nearest, box, Gaussian |
//! | [`resample`] | separable weight tables (`WeightTable`, `apply`, polyphase `apply_phased`, exact transposes) and `resize_bilinear` for any size ratio |
//! | [`blur`] | separable Gaussian blur (`gaussian_blur`) |
//! | [`taps`] | weighted sums of rows (`weighted_sum`), the inner loop of the separable passes, in AVX2 where the CPU has it |
//! | [`fixed`] | integer-factor resampling of 8-bit codes in fixed point (`resample_u8`, Q14 weights, `vpmulhrsw` sums), the single-frame upscalers' output path |
//! | [`exp`] | the exponential of a row in place (`exp_in_place`), vectorised and bit-identical to `f32::exp` (glibc) |
//! | [`gradient`] | 5-point central differences (`gradient`) |
//! | [`local`] | per-worker buffers kept from frame to frame (`with`) |
//! | [`sample`] | point sampling at fractional coordinates (`sample_bilinear`, `sample_bicubic`, `bilinear_cell`) and the bicubic backward warp (`warp_bicubic`) |
//!
//! What stays with its user: the interpolation methods and their
//! polyphase tables ([`crate::interp`]), the observation model's blurs and
//! PSFs ([`crate::observe`], built from [`kernel`]), the warp operator with
//! its adjoint ([`crate::warp::WarpOp`]), the DIS patch sampler
//! ([`crate::flow::dis`]) and pyramids ([`crate::flow::pyramid`]).
//!
//! Borders repeat the edge sample everywhere (clamped coordinates or
//! indices). Operations that run over rows do so in parallel on the current
//! rayon pool, with each row's arithmetic independent of the thread count.
//! Where two forms of one kernel differ in rounding (`keys` and `keys4`;
//! the table and point-sampler bilinear resamplers), both are kept and say
//! why: outputs are pinned bit for bit by the golden tests.

pub mod blur;
pub mod exp;
pub mod fixed;
pub mod gradient;
pub mod kernel;
pub mod local;
pub mod resample;
pub mod sample;
pub mod taps;
