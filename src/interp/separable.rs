//! The fast resampler: per-axis weight tables of the method's kernel,
//! applied by [`crate::ops::resample`] (horizontal pass in polyphase form
//! for integer factors, then vertical). Rows are independent, so they run
//! in parallel and the result is the same for any number of threads.

use std::sync::{Arc, Mutex, OnceLock};

use super::{Grid, Method};
use crate::frame::{PixelFormat, Plane};
use crate::ops::fixed::{Fixed, resample_u8};
use crate::ops::resample::{
    Phase, Phases, WeightTable, apply_phased_packed, apply_phased_strided, apply_phased_to,
};

/// The weights for upscaling `n_in` samples to `n_out` by the factor
/// `scale` with `method`, output centres placed by `grid`.
pub fn table(n_in: usize, n_out: usize, scale: f64, method: Method, grid: Grid) -> WeightTable {
    let r = method.radius();
    let taps = ((2.0 * r).ceil() as usize).max(1);
    WeightTable::build(
        n_in,
        n_out,
        taps,
        r,
        |o| grid.centre(o, scale),
        |d| method.weight(d),
    )
}

/// Polyphase form of a horizontal table: with an integer factor every
/// output of phase `p` has the same weights, so each phase is a short
/// convolution over contiguous input that the compiler vectorises.
/// `None` when the factor is not an integer.
fn phases(tx: &WeightTable, scale: f64, method: Method, grid: Grid) -> Option<Phases> {
    let s = scale as usize;
    if s as f64 != scale || s == 0 {
        return None;
    }
    let n_out = tx.index.len() / tx.taps;
    let phases = (0..s)
        .map(|p| {
            // Output s*i + p is centred at i + c in input coordinates, and
            // its first tap is i + offset, as in [`table`].
            let c = grid.centre(p, scale);
            let offset = (c - method.radius()).floor() as isize + 1;
            // The weights of an interior output of this phase: exactly the
            // table's (same arithmetic, same normalisation).
            let o = ((n_out / s / 2) * s + p).min(n_out.saturating_sub(1));
            Phase {
                offset,
                weight: tx.at(o).1.to_vec(),
            }
        })
        .collect();
    Some((s, phases))
}

/// Resamples `src` to `out_w` x `out_h` by the factor `scale`:
/// horizontal pass on the input rows, then vertical pass.
pub fn resize(
    src: &Plane,
    scale: f64,
    out_w: usize,
    out_h: usize,
    method: Method,
    grid: Grid,
) -> Plane {
    resize_clamped(src, scale, out_w, out_h, method, grid, None)
}

/// [`resize`], each output clamped to `[0, max]` when `max` is given.
pub fn resize_clamped(
    src: &Plane,
    scale: f64,
    out_w: usize,
    out_h: usize,
    method: Method,
    grid: Grid,
    max: Option<f32>,
) -> Plane {
    let mut out = Plane::new(0, 0);
    resize_into(src, scale, (out_w, out_h), method, grid, max, &mut out);
    out
}

/// [`resize_clamped`] into `out`, reshaped to `out_w` x `out_h`: a plane
/// kept from frame to frame, every sample written.
pub fn resize_into(
    src: &Plane,
    scale: f64,
    (out_w, out_h): (usize, usize),
    method: Method,
    grid: Grid,
    max: Option<f32>,
    out: &mut Plane,
) {
    let (in_w, in_h) = (src.width(), src.height());
    if out_w == 0 || out_h == 0 || in_w == 0 || in_h == 0 {
        out.reshape(out_w, out_h);
        out.data_mut().fill(0.0);
        return;
    }
    let t = tables((in_w, in_h, out_w, out_h), scale, method, grid);
    apply_phased_to(src, &t.tx, &t.ty, t.phases.as_ref(), max, out)
}

/// [`resize_into`] with outputs clamped to `format`'s range, straight to
/// its codes in `out`. 8-bit codes at an integer factor come from the
/// fixed-point passes ([`resample_u8`]: each code within one of packing
/// [`resize_clamped`]'s plane, about one in 50 off); other depths and
/// factors are the codes of packing that plane ([`apply_phased_packed`]).
pub fn resize_packed(
    src: &Plane,
    scale: f64,
    (out_w, out_h): (usize, usize),
    method: Method,
    grid: Grid,
    format: PixelFormat,
    out: &mut [u8],
) {
    let (in_w, in_h) = (src.width(), src.height());
    if out_w == 0 || out_h == 0 || in_w == 0 || in_h == 0 {
        out.fill(0);
        return;
    }
    let t = tables((in_w, in_h, out_w, out_h), scale, method, grid);
    if format.depth() == 8 {
        let fixed = t.fixed.get_or_init(|| {
            let p = t.phases.as_ref()?;
            Fixed::new(p, t.tx.len(), &t.ty)
        });
        if let Some(fixed) = fixed {
            return resample_u8(src, fixed, out);
        }
    }
    let max = Some(format.max_value());
    apply_phased_packed(src, &t.tx, &t.ty, t.phases.as_ref(), max, format, out)
}

/// [`resize`] into rows `stride` apart in `out`, from column `x0` (see
/// [`apply_phased_strided`]): the same samples, in a wider buffer.
#[allow(clippy::too_many_arguments)]
pub fn resize_strided(
    src: &Plane,
    scale: f64,
    (out_w, out_h): (usize, usize),
    method: Method,
    grid: Grid,
    out: &mut [f32],
    stride: usize,
    x0: usize,
) {
    let (in_w, in_h) = (src.width(), src.height());
    if out_w == 0 || out_h == 0 || in_w == 0 || in_h == 0 {
        for row in out.chunks_mut(stride).take(out_h) {
            row[x0..x0 + out_w].fill(0.0);
        }
        return;
    }
    let t = tables((in_w, in_h, out_w, out_h), scale, method, grid);
    apply_phased_strided(src, &t.tx, &t.ty, t.phases.as_ref(), None, out, stride, x0)
}

/// The tables of one resize.
struct Tables {
    tx: WeightTable,
    ty: WeightTable,
    phases: Option<Phases>,
    /// The fixed-point form at integer factors, made by the first 8-bit
    /// packed resize (the `f32` users never need it).
    fixed: OnceLock<Option<Fixed>>,
}

/// (input and output sizes, scale bits, method, grid).
type Key = ((usize, usize, usize, usize), u64, Method, Grid);

/// The tables of the last few resizes: a video resizes the same few plane
/// sizes every frame, and building a table (a kernel evaluation per tap,
/// `sin` for Lanczos) cost about 4% of single-frame upscaling.
static CACHE: Mutex<Vec<(Key, Arc<Tables>)>> = Mutex::new(Vec::new());
const CACHE_LEN: usize = 32;

fn tables(
    sizes: (usize, usize, usize, usize),
    scale: f64,
    method: Method,
    grid: Grid,
) -> Arc<Tables> {
    let key = (sizes, scale.to_bits(), method, grid);
    let mut cache = CACHE.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, t)) = cache.iter().find(|(k, _)| *k == key) {
        return t.clone();
    }
    let (in_w, in_h, out_w, out_h) = sizes;
    let tx = table(in_w, out_w, scale, method, grid);
    let ty = table(in_h, out_h, scale, method, grid);
    let phases = phases(&tx, scale, method, grid);
    let t = Arc::new(Tables {
        tx,
        ty,
        phases,
        fixed: OnceLock::new(),
    });
    if cache.len() == CACHE_LEN {
        cache.remove(0);
    }
    cache.push((key, t.clone()));
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_has_one_tap_and_replicates() {
        let t = table(3, 6, 2.0, Method::Nearest, Grid::Centred);
        assert_eq!(t.taps, 1);
        assert_eq!(t.index, vec![0, 0, 1, 1, 2, 2]);
        let t = table(2, 8, 4.0, Method::Nearest, Grid::Centred);
        assert_eq!(t.index, vec![0, 0, 0, 0, 1, 1, 1, 1]);
    }

    #[test]
    fn bilinear_weights_at_x2() {
        // Output 1 sits at input 0.25: 0.75 of sample 0, 0.25 of sample 1.
        let t = table(4, 8, 2.0, Method::Bilinear, Grid::Centred);
        assert_eq!(&t.index[2..4], &[0, 1]);
        assert!((t.weight[2] - 0.75).abs() < 1e-7 && (t.weight[3] - 0.25).abs() < 1e-7);
    }

    #[test]
    fn dec_grid_keeps_samples() {
        // On the decimation grid output s*i sits exactly on input i.
        let p = Plane::from_fn(5, 4, |x, y| (x * 7 + y * 3) as f32);
        for m in Method::ALL {
            let o = resize(&p, 2.0, 10, 8, m, Grid::Dec);
            for y in 0..4 {
                for x in 0..5 {
                    assert!((o.get(2 * x, 2 * y) - p.get(x, y)).abs() < 1e-4, "{m:?}");
                }
            }
        }
    }

    #[test]
    fn weights_sum_to_one() {
        for m in Method::ALL {
            let t = table(5, 15, 3.0, m, Grid::Centred);
            for w in t.weight.chunks_exact(t.taps) {
                assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn constant_stays_constant() {
        let p = Plane::filled(7, 5, 100.0);
        for m in Method::ALL {
            let o = resize(&p, 2.0, 14, 10, m, Grid::Centred);
            assert!(o.data().iter().all(|&v| (v - 100.0).abs() < 1e-3), "{m:?}");
        }
    }
}
