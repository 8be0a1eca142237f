//! NEDI, new edge-directed interpolation (Li and Orchard, "New
//! edge-directed interpolation", IEEE Trans. Image Processing 10(10), 2001).
//!
//! One 2x step on the decimation grid (LR pixel `i` is HR pixel `2i`):
//!
//! 1. the diagonal sites `(2i+1, 2j+1)` are a weighted sum of their four
//!    diagonal neighbours (LR pixels); the weights are the least-squares
//!    fit, over a [`WINDOW`] x [`WINDOW`] LR neighbourhood, of each LR pixel
//!    from its own four diagonal neighbours two HR pixels away (the
//!    "geometric duality": the covariance at the coarse scale stands in for
//!    the one at the fine scale);
//! 2. the axial sites `(2i+1, 2j)` and `(2i, 2j+1)` the same way from their
//!    four axial neighbours, now all known, on the 45-degree rotated
//!    (quincunx) lattice of the LR and diagonal sites.
//!
//! The fit is constrained to weights summing to one, which lets every
//! value be taken relative to the mean of the site's four neighbours (no
//! DC in the normal equations, so `f32` sums are accurate; a constant is
//! reproduced exactly). Where the four neighbours are flat (range below
//! [`FLAT`] of the value range) or the 4x4 system is ill-conditioned, the
//! site takes the Keys bicubic value instead ([`keys4`] at one half: what
//! the bicubic interpolator gives on the decimation grid). The estimate is
//! kept within the range of its four neighbours, as a guard against the
//! occasional wild fit; an edge-directed estimate lies there anyway.
//!
//! Larger powers of two repeat the step. The Dec grid is then exact (LR
//! pixel `i` is output `s*i`). For [`Grid::Centred`], output `o` sits at
//! LR `(o + 0.5)/s - 0.5`, which is `o - (s-1)/2` on the Dec result, so
//! that result is shifted by `(s-1)/2` HR pixels each way with a Keys
//! bicubic resampling (a weight table of [`crate::ops::resample`]). The
//! alternative tried, NEDI's own diagonal pass at those half-pixel
//! offsets (exact for even `s`: one more step's diagonal sites), measured
//! 0.18 dB worse at x2 and 0.04 dB worse at x4 under `bi` on the sample
//! clip (30 frames, training window 8), so the bicubic shift is kept.
//!
//! Borders: pass 1 clamps coordinates; pass 2 reflects them about the edge
//! samples (whole-sample symmetric), since a clamped quincunx coordinate
//! may leave the lattice and a reflected one cannot. Rows run in parallel
//! on the current rayon pool; each output depends only on its inputs, so
//! the result is the same for any number of threads.

use rayon::prelude::*;

use super::Grid;
use crate::frame::Plane;
use crate::ops::kernel::{keys, keys4};
use crate::ops::resample::{WeightTable, apply_phased};

/// Side of the training window, in lattice steps (LR pixels in pass 1).
///
/// 4 rather than the 8 of the brief's example: on the sample clip (30
/// frames, Y-PSNR gain over bicubic) 8 gains more under `dec` (+0.72 dB
/// x2, +0.48 x4, against +0.45 and +0.19 with 4) but nothing under `bi` x2
/// and loses 0.25 dB under `bi` x4 (4: +0.27 and -0.03), at twice the
/// cost (64 against 32 ms per 352x288 output, one thread).
pub const WINDOW: isize = 4;

/// Sites whose four neighbours span less than this fraction of the value
/// range are interpolated bicubically.
pub const FLAT: f32 = 0.01;

/// Tikhonov regularisation of the normal equations, relative to their
/// mean diagonal.
const RIDGE: f32 = 1e-3;

/// True when NEDI handles this scale (powers of two: 2, 4, 8).
pub fn supports(scale: usize) -> bool {
    matches!(scale, 2 | 4 | 8)
}

/// Upscales a plane by `scale` (a power of two, see [`supports`]) to
/// exactly `out_w` x `out_h` (normally `scale` times its size; other sizes
/// are cut or edge-extended), aligned with `grid` like the other
/// interpolators, values clamped to `[0, max]` when `max` is given.
///
/// # Panics
/// If [`supports`]`(scale)` is false.
pub fn upscale(
    p: &Plane,
    scale: usize,
    out_w: usize,
    out_h: usize,
    grid: Grid,
    max: Option<f32>,
) -> Plane {
    assert!(supports(scale), "NEDI upscales by 2, 4 or 8, not {scale}");
    if out_w == 0 || out_h == 0 || p.width() == 0 || p.height() == 0 {
        return Plane::new(out_w, out_h);
    }
    let flat = FLAT * unit(p, max);
    let mut d = step(p, flat);
    for _ in 1..scale.trailing_zeros() {
        d = step(&d, flat);
    }
    match grid {
        Grid::Dec => {
            let mut out = Plane::new(out_w, out_h);
            out.data_mut()
                .par_chunks_mut(out_w)
                .enumerate()
                .for_each(|(y, row)| {
                    for (x, v) in row.iter_mut().enumerate() {
                        let s = d.get_clamped(x as isize, y as isize);
                        *v = max.map_or(s, |m| s.clamp(0.0, m));
                    }
                });
            out
        }
        Grid::Centred => {
            let off = (scale as f64 - 1.0) / 2.0;
            let table = |n_in, n_out| {
                WeightTable::build(n_in, n_out, 4, 2.0, |o| o as f64 - off, |x| keys(x, -0.5))
            };
            let (tx, ty) = (table(d.width(), out_w), table(d.height(), out_h));
            apply_phased(&d, &tx, &ty, None, max)
        }
    }
}

/// The value range the flatness threshold is relative to: `max` when
/// given, else the input's own range (so the result does not depend on the
/// units of the plane).
fn unit(p: &Plane, max: Option<f32>) -> f32 {
    max.unwrap_or_else(|| {
        let (lo, hi) = p
            .data()
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            });
        hi - lo
    })
}

/// One 2x NEDI step on the decimation grid: `l` (w x h) to 2w x 2h.
fn step(l: &Plane, flat: f32) -> Plane {
    let (w, h) = (l.width(), l.height());
    let (hw, hh) = (2 * w, 2 * h);
    let diag = diagonal(l, (0, 0), w, h, flat);
    // The quincunx lattice: LR samples and the diagonal sites.
    let mut q = Plane::new(hw, hh);
    q.data_mut()
        .par_chunks_mut(hw)
        .enumerate()
        .for_each(|(y, row)| {
            let src = if y % 2 == 0 {
                l.row(y / 2)
            } else {
                diag.row(y / 2)
            };
            for (x, &v) in src.iter().enumerate() {
                row[2 * x + y % 2] = v;
            }
        });
    let mut out = Plane::new(hw, hh);
    out.data_mut()
        .par_chunks_mut(hw)
        .enumerate()
        .for_each(|(y, row)| {
            for (x, v) in row.iter_mut().enumerate() {
                *v = if (x + y) % 2 == 0 {
                    q.get(x, y)
                } else {
                    axial(&q, l, x, y, flat)
                };
            }
        });
    out
}

/// The four diagonal lags, in the order of the site's neighbours
/// `(i, j), (i+1, j), (i, j+1), (i+1, j+1)`.
const DIAGONAL: [(isize, isize); 4] = [(-1, -1), (1, -1), (-1, 1), (1, 1)];

/// The four axial lags of pass 2 (twice the site's, which are
/// left, right, up, down).
const AXIAL: [(isize, isize); 4] = [(-2, 0), (2, 0), (0, -2), (0, 2)];

/// Pass 1: the `nx` x `ny` values at `src` positions
/// `(k0.0 + a + 0.5, k0.1 + b + 0.5)`, each from the four samples around it.
fn diagonal(src: &Plane, k0: (isize, isize), nx: usize, ny: usize, flat: f32) -> Plane {
    let mut out = Plane::new(nx, ny);
    let half = keys4(0.5);
    let get = |x: isize, y: isize| src.get_clamped(x, y);
    let (w, h) = (src.width() as isize, src.height() as isize);
    let data = src.data();
    let direct = |x: isize, y: isize| data[(y * w + x) as usize];
    out.data_mut()
        .par_chunks_mut(nx)
        .enumerate()
        .for_each(|(b, row)| {
            let j = k0.1 + b as isize;
            for (a, v) in row.iter_mut().enumerate() {
                let i = k0.0 + a as isize;
                let n = [get(i, j), get(i + 1, j), get(i, j + 1), get(i + 1, j + 1)];
                let e = ((1, 0), (0, 1));
                let fit = if inside(i, j, w, h) {
                    estimate(&direct, (i, j), e, &DIAGONAL, n, flat)
                } else {
                    estimate(&get, (i, j), e, &DIAGONAL, n, flat)
                };
                *v = fit.unwrap_or_else(|| {
                    // Keys bicubic at (i + 0.5, j + 0.5).
                    let mut acc = 0.0;
                    for (dy, wy) in (-1..3).zip(half) {
                        let r: f32 = (-1..3)
                            .zip(half)
                            .map(|(dx, wx)| wx * get(i + dx, j + dy))
                            .sum();
                        acc += wy * r;
                    }
                    acc
                });
            }
        });
    out
}

/// Pass 2: the axial site `(x, y)` (`x + y` odd) of the quincunx plane
/// `q`, whose LR plane is `l`.
fn axial(q: &Plane, l: &Plane, x: usize, y: usize, flat: f32) -> f32 {
    let (w, h) = (q.width() as isize, q.height() as isize);
    let get = |x: isize, y: isize| q.get(reflect(x, w), reflect(y, h));
    let data = q.data();
    let direct = |x: isize, y: isize| data[(y * w + x) as usize];
    let (x, y) = (x as isize, y as isize);
    let n = [get(x - 1, y), get(x + 1, y), get(x, y - 1), get(x, y + 1)];
    // Training points: the quincunx lattice around the site, stepped along
    // the diagonals from its left neighbour.
    let e = ((1, 1), (1, -1));
    let fit = if inside(x, y, w, h) {
        estimate(&direct, (x - 1, y), e, &AXIAL, n, flat)
    } else {
        estimate(&get, (x - 1, y), e, &AXIAL, n, flat)
    };
    fit.unwrap_or_else(|| {
        // Keys bicubic along the axis, from the LR samples.
        let half = keys4(0.5);
        let (i, j) = (x / 2, y / 2);
        if x % 2 == 1 {
            (-1..3)
                .zip(half)
                .map(|(d, wd)| wd * l.get_clamped(i + d, j))
                .sum()
        } else {
            (-1..3)
                .zip(half)
                .map(|(d, wd)| wd * l.get_clamped(i, j + d))
                .sum()
        }
    })
}

/// True when every sample the fit of the site at `(x, y)` reads (either
/// pass: window and lags within `WINDOW + 2` each way) is inside a `w` x
/// `h` plane, so it can be read without clamping or reflection.
#[inline]
fn inside(x: isize, y: isize, w: isize, h: isize) -> bool {
    let r = WINDOW + 2;
    x >= r && y >= r && x + r < w && y + r < h
}

/// `i` reflected into `0..n` about the edge samples; keeps the parity of
/// `i` when `n` is even.
#[inline]
fn reflect(i: isize, n: isize) -> usize {
    if n == 1 {
        return 0;
    }
    let p = 2 * (n - 1);
    let m = i.rem_euclid(p);
    (if m < n { m } else { p - m }) as usize
}

/// The NEDI estimate of a site from its four neighbours `n`: the weights
/// that best predict each training point `base + a*e.0 + b*e.1` (`a`, `b`
/// over the window) from its four neighbours at `lags`, summing to one.
/// `None` for a flat neighbourhood or an ill-conditioned system.
#[inline]
fn estimate(
    get: &impl Fn(isize, isize) -> f32,
    base: (isize, isize),
    e: ((isize, isize), (isize, isize)),
    lags: &[(isize, isize); 4],
    n: [f32; 4],
    flat: f32,
) -> Option<f32> {
    let lo = n.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = n.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if hi - lo <= flat {
        return None;
    }
    let m = 0.25 * (n[0] + n[1] + n[2] + n[3]);
    // Normal equations R a = c, upper triangle of R row by row.
    let mut r = [0.0f32; 10];
    let mut c = [0.0f32; 4];
    for b in (1 - WINDOW / 2)..=(WINDOW / 2) {
        for a in (1 - WINDOW / 2)..=(WINDOW / 2) {
            let px = base.0 + a * e.0.0 + b * e.1.0;
            let py = base.1 + a * e.0.1 + b * e.1.1;
            let y = get(px, py) - m;
            let v = lags.map(|(dx, dy)| get(px + dx, py + dy) - m);
            let mut k = 0;
            for i in 0..4 {
                c[i] += v[i] * y;
                for j in i..4 {
                    r[k] += v[i] * v[j];
                    k += 1;
                }
            }
        }
    }
    let alpha = solve_sum_one(r, c)?;
    let v = m + (0..4).map(|k| alpha[k] * (n[k] - m)).sum::<f32>();
    v.is_finite().then(|| v.clamp(lo, hi))
}

/// The least-squares weights for the normal equations `R a = c` (`r` the
/// upper triangle of R) under `sum(a) = 1`:
/// `a = R^-1 c + (1 - 1'R^-1 c) / (1'R^-1 1) R^-1 1`, R ridge-regularised.
/// `None` when R is (numerically) singular.
///
/// A hand-written 4x4 Cholesky: the project prefers a linear-algebra crate
/// for real solves, but a fixed 4x4 system per pixel is cheaper inline than
/// any general routine, and needs no dependency.
// Triangular loops over a 4x4 matrix read best with indices.
#[allow(clippy::needless_range_loop)]
fn solve_sum_one(r: [f32; 10], c: [f32; 4]) -> Option<[f32; 4]> {
    let mut m = [[0.0f64; 4]; 4];
    let mut k = 0;
    for i in 0..4 {
        for j in i..4 {
            m[i][j] = r[k] as f64;
            m[j][i] = r[k] as f64;
            k += 1;
        }
    }
    let trace = (0..4).map(|i| m[i][i]).sum::<f64>() / 4.0;
    if !trace.is_finite() || trace <= 0.0 {
        return None;
    }
    let ridge = RIDGE as f64 * trace;
    for (i, row) in m.iter_mut().enumerate() {
        row[i] += ridge;
    }
    // Cholesky: m = L L'.
    let mut l = [[0.0f64; 4]; 4];
    for i in 0..4 {
        for j in 0..=i {
            let s = m[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                // A pivot this small against the diagonal: ill-conditioned.
                if s <= 1e-6 * trace {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let solve = |b: [f64; 4]| {
        let mut z = [0.0f64; 4];
        for i in 0..4 {
            z[i] = (b[i] - (0..i).map(|k| l[i][k] * z[k]).sum::<f64>()) / l[i][i];
        }
        let mut x = [0.0f64; 4];
        for i in (0..4).rev() {
            x[i] = (z[i] - (i + 1..4).map(|k| l[k][i] * x[k]).sum::<f64>()) / l[i][i];
        }
        x
    };
    let x1 = solve(c.map(|v| v as f64));
    let x2 = solve([1.0; 4]);
    let (s1, s2) = (x1.iter().sum::<f64>(), x2.iter().sum::<f64>());
    let t = (1.0 - s1) / s2;
    let a = [0, 1, 2, 3].map(|k| (x1[k] + t * x2[k]) as f32);
    a.iter().all(|v| v.is_finite()).then_some(a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::sample_luma as carphone;
    use crate::interp::{Method, resize_plane};
    use crate::metrics::psnr;

    fn decimate(p: &Plane, s: usize) -> Plane {
        Plane::from_fn(p.width() / s, p.height() / s, |x, y| p.get(s * x, s * y))
    }

    #[test]
    fn supported_scales() {
        assert!(supports(2) && supports(4) && supports(8));
        assert!(!supports(1) && !supports(3) && !supports(6) && !supports(16));
    }

    #[test]
    fn constant_stays_constant() {
        for c in [0.0f32, 0.37, 100.0, 1023.0] {
            let p = Plane::filled(9, 7, c);
            for s in [2, 4, 8] {
                for grid in [Grid::Dec, Grid::Centred] {
                    let o = upscale(&p, s, 9 * s, 7 * s, grid, None);
                    assert_eq!((o.width(), o.height()), (9 * s, 7 * s));
                    let worst = o.data().iter().map(|v| (v - c).abs()).fold(0.0, f32::max);
                    assert!(worst <= 1e-5 * c.max(1.0), "{c} x{s} {grid:?}: {worst}");
                }
            }
        }
    }

    #[test]
    fn dec_grid_keeps_the_samples() {
        let p = carphone();
        for s in [2, 4, 8] {
            let lr = Plane::from_fn(40, 30, |x, y| p.get(60 + x, 50 + y));
            let o = upscale(&lr, s, 40 * s, 30 * s, Grid::Dec, Some(255.0));
            for y in 0..30 {
                for x in 0..40 {
                    assert_eq!(o.get(s * x, s * y), lr.get(x, y), "x{s} ({x}, {y})");
                }
            }
        }
    }

    /// An anti-aliased step edge (20 to 230) through `(cx, cy)` at `deg`
    /// degrees from the horizontal, 8x8 supersampled.
    fn edge(w: usize, h: usize, deg: f64) -> Plane {
        let (s, c) = deg.to_radians().sin_cos();
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        Plane::from_fn(w, h, |x, y| {
            let mut inside = 0;
            for sy in 0..8 {
                for sx in 0..8 {
                    let px = x as f64 + (sx as f64 + 0.5) / 8.0 - 0.5 - cx;
                    let py = y as f64 + (sy as f64 + 0.5) / 8.0 - 0.5 - cy;
                    // Signed distance from the line of direction (c, s).
                    if px * -s + py * c > 0.0 {
                        inside += 1;
                    }
                }
            }
            20.0 + 210.0 * inside as f32 / 64.0
        })
    }

    /// PSNR against `truth` over the HR pixels within 3 of the edge line,
    /// away from the borders.
    fn psnr_near_edge(truth: &Plane, o: &Plane, deg: f64) -> f64 {
        let (s, c) = deg.to_radians().sin_cos();
        let (cx, cy) = (truth.width() as f64 / 2.0, truth.height() as f64 / 2.0);
        let (mut sum, mut n) = (0.0f64, 0usize);
        for y in 8..truth.height() - 8 {
            for x in 8..truth.width() - 8 {
                let d = (x as f64 - cx) * -s + (y as f64 - cy) * c;
                if d.abs() <= 3.0 {
                    let e = (truth.get(x, y) - o.get(x, y)) as f64;
                    sum += e * e;
                    n += 1;
                }
            }
        }
        10.0 * (255.0f64.powi(2) / (sum / n as f64)).log10()
    }

    /// Jaggedness: the mean absolute second difference of the edge
    /// position (the column where each row crosses the mid level) along
    /// the edge. A straight edge has none; staircasing shows up as steps.
    fn edge_wobble(o: &Plane, mid: f32) -> f64 {
        let pos: Vec<f64> = (8..o.height() - 8)
            .filter_map(|y| {
                let r = o.row(y);
                (8..o.width() - 9).find_map(|x| {
                    let (a, b) = (r[x], r[x + 1]);
                    ((a - mid) * (b - mid) <= 0.0 && a != b)
                        .then(|| x as f64 + ((mid - a) / (b - a)) as f64)
                })
            })
            .collect();
        let d2: Vec<f64> = pos
            .windows(3)
            .map(|t| (t[0] - 2.0 * t[1] + t[2]).abs())
            .collect();
        d2.iter().sum::<f64>() / d2.len() as f64
    }

    /// NEDI and bicubic on `truth` (an edge at `deg`) decimated x2: each
    /// one's PSNR near the edge and its wobble at the level `mid`. A steep
    /// edge (over 45 degrees from the horizontal) is crossed once by each
    /// row; a shallow one is measured along columns by transposing.
    fn jaggedness(truth: &Plane, deg: f64, mid: f32) -> [(f64, f64); 2] {
        let lr = decimate(truth, 2);
        let (w, h) = (truth.width(), truth.height());
        let ne = upscale(&lr, 2, w, h, Grid::Dec, Some(255.0));
        let bc = resize_plane(&lr, 2, w, h, Method::Bicubic, Grid::Dec);
        let t = |p: &Plane| Plane::from_fn(p.height(), p.width(), |x, y| p.get(y, x));
        [ne, bc].map(|o| {
            let along = if deg < 45.0 { t(&o) } else { o.clone() };
            (psnr_near_edge(truth, &o, deg), edge_wobble(&along, mid))
        })
    }

    #[test]
    fn edges_are_less_jagged_than_bicubic() {
        for deg in [60.0, 30.0] {
            let [(pn, wn), (pb, wb)] = jaggedness(&edge(128, 128, deg), deg, 125.0);
            println!(
                "{deg} deg: PSNR near edge NEDI {pn:.2} bicubic {pb:.2} dB, wobble {wn:.4} {wb:.4} px"
            );
            assert!(pn > pb + 1.0, "{deg}: {pn} vs {pb}");
            assert!(wn < 0.7 * wb, "{deg}: {wn} vs {wb}");
        }
    }

    /// A real edge of the sample: the steepest monotonic 4-pixel step along
    /// a row of carphone's first frame, laid out as a straight edge through
    /// the centre at `deg` from the horizontal (the cross-section at signed
    /// distance `d` is the step's samples, linear between them, flat
    /// beyond); also the level halfway up the step.
    fn real_edge(w: usize, h: usize, deg: f64) -> (Plane, f32) {
        let p = carphone();
        let mut best = (0.0f32, 0usize, 0usize);
        for y in 16..128 {
            let r = p.row(y);
            for x in 16..156 {
                let monotonic = (x..x + 4).all(|i| r[i + 1] > r[i]);
                if monotonic && r[x + 4] - r[x] > best.0 {
                    best = (r[x + 4] - r[x], x, y);
                }
            }
        }
        let (_, x0, y0) = best;
        let prof: Vec<f32> = (0..5).map(|i| p.get(x0 + i, y0)).collect();
        let (s, c) = deg.to_radians().sin_cos();
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        let plane = Plane::from_fn(w, h, |x, y| {
            let d = (x as f64 - cx) * -s + (y as f64 - cy) * c;
            let t = (d + 2.0).clamp(0.0, 4.0);
            let i = (t.floor() as usize).min(3);
            let f = (t - i as f64) as f32;
            prof[i] + f * (prof[i + 1] - prof[i])
        });
        (plane, (prof[0] + prof[4]) / 2.0)
    }

    #[test]
    fn a_rotated_real_edge_is_less_jagged_than_bicubic() {
        for deg in [60.0, 30.0] {
            let (truth, mid) = real_edge(128, 128, deg);
            let [(pn, wn), (pb, wb)] = jaggedness(&truth, deg, mid);
            println!(
                "real edge, {deg} deg: PSNR near edge NEDI {pn:.2} bicubic {pb:.2} dB, \
                 wobble {wn:.4} {wb:.4} px"
            );
            assert!(pn > pb, "{deg}: {pn} vs {pb}");
            assert!(wn < 0.8 * wb, "{deg}: {wn} vs {wb}");
        }
    }

    #[test]
    fn real_frame_beats_bicubic_under_decimation() {
        let hr = carphone();
        let lr = decimate(&hr, 2);
        let ne = upscale(&lr, 2, 176, 144, Grid::Dec, Some(255.0));
        let bc = resize_plane(&lr, 2, 176, 144, Method::Bicubic, Grid::Dec);
        let (pn, pb) = (psnr(&hr, &ne, 255.0, 4), psnr(&hr, &bc, 255.0, 4));
        println!("carphone dec x2: NEDI {pn:.3} dB, bicubic {pb:.3} dB");
        assert!(pn > pb, "{pn} vs {pb}");
    }

    #[test]
    fn centred_grid_is_aligned() {
        // A bicubic-antialiased x2 downscale (the `bi` model) sits on the
        // centred grid: NEDI there is as close to the truth as bicubic,
        // while the same input placed on the Dec grid (half an HR pixel
        // off) is far worse.
        let hr = carphone();
        let lr = crate::observe::Observation::new(176, 144, 2, crate::observe::Blur::Bicubic)
            .degrade(&hr);
        let up = |g| upscale(&lr, 2, 176, 144, g, Some(255.0));
        let bc = resize_plane(&lr, 2, 176, 144, Method::Bicubic, Grid::Centred);
        let (pc, pd) = (
            psnr(&hr, &up(Grid::Centred), 255.0, 8),
            psnr(&hr, &up(Grid::Dec), 255.0, 8),
        );
        let pb = psnr(&hr, &bc, 255.0, 8);
        println!("carphone bi x2: NEDI centred {pc:.3} dB, on Dec {pd:.3} dB, bicubic {pb:.3} dB");
        assert!(pc > pb - 0.3 && pc > pd + 2.0, "{pc} {pd} {pb}");
    }

    #[test]
    fn odd_and_off_by_one_sizes() {
        let p = carphone();
        for (w, h) in [(1, 1), (1, 5), (2, 3), (13, 7), (33, 17)] {
            let lr = Plane::from_fn(w, h, |x, y| p.get(50 + 3 * x, 40 + 5 * y));
            for s in [2, 4, 8] {
                for (ow, oh) in [
                    (s * w, s * h),
                    (s * w + 1, s * h - 1),
                    (s * w - 1, s * h + 1),
                ] {
                    for grid in [Grid::Dec, Grid::Centred] {
                        let o = upscale(&lr, s, ow, oh, grid, Some(255.0));
                        assert_eq!((o.width(), o.height()), (ow, oh));
                        assert!(
                            o.data()
                                .iter()
                                .all(|v| v.is_finite() && (0.0..=255.0).contains(v)),
                            "{w}x{h} x{s} to {ow}x{oh} {grid:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn parallel_equals_serial() {
        let lr = decimate(&carphone(), 2);
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| upscale(&lr, 4, 352, 288, Grid::Centred, Some(255.0)))
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn reflection_keeps_parity() {
        for n in [2isize, 4, 6] {
            for i in -10..20 {
                let r = reflect(i, n) as isize;
                assert!((0..n).contains(&r) && (r - i).rem_euclid(2) == 0, "{i} {n}");
            }
        }
        assert_eq!(reflect(-1, 5), 1);
        assert_eq!(reflect(5, 5), 3);
    }
}
