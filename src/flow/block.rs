//! Full-search block matching, densified: the block-based motion
//! estimation of the seed report (section 2.2.1).
//!
//! 1. A is cut into square blocks of side [`Params::block`] (clipped to
//!    the frame on tiny frames). The cells of the grid start at multiples
//!    of the side; the last block of a row or column is moved back to end
//!    flush with the frame edge, so every block is whole (it overlaps its
//!    neighbour) and the last cell's pixels take its vector.
//! 2. Integer search: every displacement within `+-`[`Params::range`]
//!    pixels of the search centre (0, or the rounded `init` at the block
//!    centre) is scored by SAD or by the sum of squared differences (MSE
//!    up to the block's constant pixel count). Candidates reaching outside
//!    B are allowed: B is read with its edge samples repeated (clamped
//!    coordinates, as everywhere in [`crate::ops`]), through a copy of B
//!    padded by the range so the inner loop runs on contiguous row slices.
//!    The search centre is clamped so the centred block lies inside B.
//! 3. Half-pixel refinement at the 8 neighbours of the best integer
//!    vector, then (with [`Subpel::Quarter`]) quarter-pixel refinement at
//!    the 8 neighbours of the best half-pixel vector, B interpolated by
//!    [`sample_bicubic`] or [`sample_bilinear`] at the candidate positions
//!    (clamped at the edges, consistent with the padding of step 2).
//! 4. Dense field: each pixel takes its cell's block vector, or with
//!    [`Params::smooth`] the bilinear interpolation of the block vectors
//!    between the block centres (constant beyond the outermost centres).
//!
//! Ties in the cost are broken towards the smaller displacement from the
//! search centre, then towards the candidate visited first (the centre,
//! then row-major), so flat regions and identical frames give the
//! centre's vector. Blocks are independent and run in parallel over rows
//! of blocks; each block's arithmetic is fixed, so the output does not
//! depend on the number of threads.

use std::borrow::Cow;

use rayon::prelude::*;

use super::Flow;
use crate::frame::Plane;
use crate::ops::sample::{sample_bicubic, sample_bilinear};

/// The matching criterion of a block against a candidate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Criterion {
    /// Sum of absolute differences.
    Sad,
    /// Mean of squared differences.
    Mse,
}

/// Sub-pixel refinement after the integer search.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Subpel {
    /// Integer vectors only.
    None,
    /// The 8 half-pixel neighbours of the best integer vector.
    Half,
    /// Half-pixel, then the 8 quarter-pixel neighbours of the best one.
    Quarter,
}

/// Block-matching parameters; intensities are in `[0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Block side in pixels (`m = n`; clipped to the frame, at least 1).
    pub block: usize,
    /// Integer search range: displacements up to `+-range` pixels on each
    /// axis around the search centre (full search, `(2 range + 1)^2`
    /// candidates).
    pub range: usize,
    pub criterion: Criterion,
    pub subpel: Subpel,
    /// Densify by bilinear interpolation between block centres instead
    /// of assigning each block's vector to its pixels.
    pub smooth: bool,
    /// Interpolate B for the sub-pixel candidates by Keys bicubic
    /// ([`sample_bicubic`]); bilinear ([`sample_bilinear`]) if false.
    pub bicubic: bool,
    /// Replace each block vector by the component-wise median of its 3x3
    /// block neighbourhood (clipped at the grid edges) before
    /// densification: removes isolated outliers.
    pub median: bool,
}

impl Default for Params {
    fn default() -> Self {
        // Mean EPE (border 8) on flow::synth x2 views of the sample
        // (88x72; tests/flow_block.rs `measure_defaults`), shifts
        // (0.37, -0.61) / (2.5, -1.25) / the smooth non-rigid warp:
        //   8 Sad Quarter smooth median   0.191 / 0.184 / 0.149
        //   8 Mse Quarter smooth median   0.193 / 0.139 / 0.144  (chosen)
        //   8 Mse Half    smooth median   0.216 / 0.330 / 0.213
        //   8 Mse Quarter smooth, no median 0.769 / 0.831 / 0.380
        //   8 Mse Quarter median, no smooth 0.221 / 0.141 / 0.201
        // Without the median, blocks in flat regions take arbitrary
        // vectors; bilinear B in the refinement is 2-10% worse than
        // bicubic; MSE also stops its rows earlier (faster than SAD).
        Params {
            block: 8,
            range: 7,
            criterion: Criterion::Mse,
            subpel: Subpel::Quarter,
            smooth: true,
            bicubic: true,
            median: true,
        }
    }
}

/// Flow from `a` to `b` (unit-range luma planes of the same size),
/// optionally starting the search around `init` (resized to the frame if
/// its size differs; each block searches around its rounded value at the
/// block centre).
pub fn flow(a: &Plane, b: &Plane, p: &Params, init: Option<&Flow>) -> Flow {
    let (w, h) = (a.width(), a.height());
    assert_eq!(
        (w, h),
        (b.width(), b.height()),
        "block matching needs two frames of one size"
    );
    if w == 0 || h == 0 {
        return Flow::zero(w, h);
    }
    let init = init.map(|f| {
        if (f.width(), f.height()) == (w, h) {
            Cow::Borrowed(f)
        } else {
            Cow::Owned(f.resized(w, h))
        }
    });
    let side = p.block.max(1);
    let xs = grid(w, side);
    let ys = grid(h, side);
    let vectors = match (p.criterion, p.bicubic) {
        (Criterion::Sad, true) => {
            search::<Sad, _>(a, b, p, init.as_deref(), &xs, &ys, sample_bicubic)
        }
        (Criterion::Sad, false) => {
            search::<Sad, _>(a, b, p, init.as_deref(), &xs, &ys, sample_bilinear)
        }
        (Criterion::Mse, true) => {
            search::<Sq, _>(a, b, p, init.as_deref(), &xs, &ys, sample_bicubic)
        }
        (Criterion::Mse, false) => {
            search::<Sq, _>(a, b, p, init.as_deref(), &xs, &ys, sample_bilinear)
        }
    };
    let vectors = if p.median { median3(&vectors) } else { vectors };
    densify(w, h, side, &xs, &ys, &vectors, p.smooth)
}

/// The component-wise median of each block's 3x3 neighbourhood of
/// vectors (fewer at the grid edges; an even count takes the mean of the
/// middle two).
fn median3(v: &[Vec<(f32, f32)>]) -> Vec<Vec<(f32, f32)>> {
    let (rows, cols) = (v.len(), v[0].len());
    let med = |xs: &mut Vec<f32>| {
        xs.sort_by(f32::total_cmp);
        let n = xs.len();
        if n % 2 == 1 {
            xs[n / 2]
        } else {
            0.5 * (xs[n / 2 - 1] + xs[n / 2])
        }
    };
    (0..rows)
        .map(|j| {
            (0..cols)
                .map(|i| {
                    let (mut us, mut vs) = (Vec::with_capacity(9), Vec::with_capacity(9));
                    for r in &v[j.saturating_sub(1)..(j + 2).min(rows)] {
                        for &(u, w) in &r[i.saturating_sub(1)..(i + 2).min(cols)] {
                            us.push(u);
                            vs.push(w);
                        }
                    }
                    (med(&mut us), med(&mut vs))
                })
                .collect()
        })
        .collect()
}

/// The blocks along an axis of `len` samples: one per cell of `side`
/// (the last cell may be shorter), each block's origin and length (the
/// last block flush with the end, so whole unless `len < side`).
fn grid(len: usize, side: usize) -> Vec<(usize, usize)> {
    let bs = side.min(len);
    (0..len.div_ceil(side))
        .map(|i| ((i * side).min(len - bs), bs))
        .collect()
}

/// The per-sample error of a criterion.
trait Err {
    fn e(d: f32) -> f32;
}

struct Sad;
impl Err for Sad {
    #[inline(always)]
    fn e(d: f32) -> f32 {
        d.abs()
    }
}

/// Squared difference: the MSE up to the block's constant pixel count.
struct Sq;
impl Err for Sq {
    #[inline(always)]
    fn e(d: f32) -> f32 {
        d * d
    }
}

/// The cost of one block row against one candidate row (same length):
/// eight running sums, so the loop vectorises, added in a fixed order.
#[inline(always)]
fn row_cost<E: Err>(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0f32; 8];
    let mut ac = a.chunks_exact(8);
    let mut bc = b.chunks_exact(8);
    for (x, y) in (&mut ac).zip(&mut bc) {
        for k in 0..8 {
            acc[k] += E::e(x[k] - y[k]);
        }
    }
    for (k, (x, y)) in ac.remainder().iter().zip(bc.remainder()).enumerate() {
        acc[k] += E::e(x - y);
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))
}

/// B with its edge samples repeated `r` deep on every side.
struct Padded {
    data: Vec<f32>,
    stride: usize,
    r: usize,
}

impl Padded {
    fn new(b: &Plane, r: usize) -> Self {
        let (w, h) = (b.width(), b.height());
        let stride = w + 2 * r;
        let mut data = vec![0f32; stride * (h + 2 * r)];
        data.par_chunks_mut(stride)
            .enumerate()
            .for_each(|(py, row)| {
                let src = b.row(py.saturating_sub(r).min(h - 1));
                let (left, rest) = row.split_at_mut(r);
                let (mid, right) = rest.split_at_mut(w);
                left.fill(src[0]);
                mid.copy_from_slice(src);
                right.fill(src[w - 1]);
            });
        Padded { data, stride, r }
    }

    /// `len` samples of B's row `y` from column `x` (both may be negative
    /// down to `-r`, and reach `r` past the far edge).
    #[inline(always)]
    fn row(&self, x: isize, y: isize, len: usize) -> &[f32] {
        let r = self.r as isize;
        let start = (y + r) as usize * self.stride + (x + r) as usize;
        &self.data[start..start + len]
    }
}

/// A scored candidate: lower cost wins, then the smaller squared distance
/// from the search centre; on a full tie the earlier candidate stays.
#[derive(Clone, Copy)]
struct Best {
    cost: f32,
    dist2: f32,
    d: (f32, f32),
}

impl Best {
    #[inline]
    fn offer(&mut self, cost: f32, d: (f32, f32), centre: (f32, f32)) {
        if cost > self.cost {
            return;
        }
        let (ex, ey) = (d.0 - centre.0, d.1 - centre.1);
        let dist2 = ex * ex + ey * ey;
        if cost < self.cost || dist2 < self.dist2 {
            *self = Best { cost, dist2, d };
        }
    }
}

/// Every block's vector, block row by block row.
fn search<E: Err, S: Fn(&Plane, f32, f32) -> f32 + Sync>(
    a: &Plane,
    b: &Plane,
    p: &Params,
    init: Option<&Flow>,
    xs: &[(usize, usize)],
    ys: &[(usize, usize)],
    sample: S,
) -> Vec<Vec<(f32, f32)>> {
    let (w, h) = (a.width(), a.height());
    let r = p.range;
    let pad = Padded::new(b, r);
    ys.par_iter()
        .map(|&(y0, bh)| {
            let mut cand = vec![0f32; xs.first().map_or(0, |x| x.1) * bh];
            xs.iter()
                .map(|&(x0, bw)| {
                    let centre = (
                        search_centre(init, x0, bw, w, true, y0, bh),
                        search_centre(init, y0, bh, h, false, x0, bw),
                    );
                    let best = integer::<E>(a, &pad, x0, y0, bw, bh, centre, r);
                    let c = (centre.0 as f32, centre.1 as f32);
                    let mut best = best;
                    let steps: &[f32] = match p.subpel {
                        Subpel::None => &[],
                        Subpel::Half => &[0.5],
                        Subpel::Quarter => &[0.5, 0.25],
                    };
                    for &s in steps {
                        best = refine::<E, S>(a, b, x0, y0, bw, bh, best, c, s, &sample, &mut cand);
                    }
                    best.d
                })
                .collect()
        })
        .collect()
}

/// The integer search centre of a block on one axis: 0 without `init`,
/// else `init` at the block centre rounded, clamped so that the block
/// moved by it lies inside B (`o`, `len` the block on this axis, `n` the
/// frame's extent; `other_o`, `other_len` the block on the other axis).
fn search_centre(
    init: Option<&Flow>,
    o: usize,
    len: usize,
    n: usize,
    horizontal: bool,
    other_o: usize,
    other_len: usize,
) -> isize {
    let Some(f) = init else { return 0 };
    let c = o as f32 + (len - 1) as f32 * 0.5;
    let oc = other_o as f32 + (other_len - 1) as f32 * 0.5;
    let v = if horizontal {
        sample_bilinear(&f.u, c, oc)
    } else {
        sample_bilinear(&f.v, oc, c)
    };
    let v = if v.is_finite() { v.round() as isize } else { 0 };
    v.clamp(-(o as isize), (n - len) as isize - o as isize)
}

/// The full integer search of one block around `centre`.
#[allow(clippy::too_many_arguments)]
fn integer<E: Err>(
    a: &Plane,
    pad: &Padded,
    x0: usize,
    y0: usize,
    bw: usize,
    bh: usize,
    centre: (isize, isize),
    r: usize,
) -> Best {
    let r = r as isize;
    // Stops summing once past `bound` and returns infinity: such a
    // candidate loses (partial sums of non-negative terms only grow).
    let cost = |dx: isize, dy: isize, bound: f32| -> f32 {
        let mut total = 0f32;
        for j in 0..bh {
            let ar = &a.row(y0 + j)[x0..x0 + bw];
            let br = pad.row(x0 as isize + dx, (y0 + j) as isize + dy, bw);
            total += row_cost::<E>(ar, br);
            if total > bound {
                return f32::INFINITY;
            }
        }
        total
    };
    let c = (centre.0 as f32, centre.1 as f32);
    let mut best = Best {
        cost: cost(centre.0, centre.1, f32::INFINITY),
        dist2: 0.0,
        d: c,
    };
    for dy in centre.1 - r..=centre.1 + r {
        for dx in centre.0 - r..=centre.0 + r {
            if (dx, dy) == centre {
                continue;
            }
            best.offer(cost(dx, dy, best.cost), (dx as f32, dy as f32), c);
        }
    }
    best
}

/// The 8 neighbours at `step` around the best vector so far, B sampled
/// by `sample` into `cand`.
#[allow(clippy::too_many_arguments)]
fn refine<E: Err, S: Fn(&Plane, f32, f32) -> f32>(
    a: &Plane,
    b: &Plane,
    x0: usize,
    y0: usize,
    bw: usize,
    bh: usize,
    best: Best,
    centre: (f32, f32),
    step: f32,
    sample: &S,
    cand: &mut [f32],
) -> Best {
    let mut out = best;
    let cand = &mut cand[..bw * bh];
    for j in -1i32..=1 {
        for i in -1i32..=1 {
            if (i, j) == (0, 0) {
                continue;
            }
            let d = (best.d.0 + i as f32 * step, best.d.1 + j as f32 * step);
            let mut total = 0f32;
            for (jj, row) in cand.chunks_exact_mut(bw).enumerate() {
                let y = (y0 + jj) as f32 + d.1;
                for (ii, c) in row.iter_mut().enumerate() {
                    *c = sample(b, (x0 + ii) as f32 + d.0, y);
                }
                total += row_cost::<E>(&a.row(y0 + jj)[x0..x0 + bw], row);
                if total > out.cost {
                    total = f32::INFINITY;
                    break;
                }
            }
            out.offer(total, d, centre);
        }
    }
    out
}

/// The dense field from the block vectors (`vectors[row][col]`).
fn densify(
    w: usize,
    h: usize,
    side: usize,
    xs: &[(usize, usize)],
    ys: &[(usize, usize)],
    vectors: &[Vec<(f32, f32)>],
    smooth: bool,
) -> Flow {
    let mut f = Flow::zero(w, h);
    let tx = axis_table(w, side, xs, smooth);
    let ty = axis_table(h, side, ys, smooth);
    f.u.data_mut()
        .par_chunks_mut(w)
        .zip(f.v.data_mut().par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (ur, vr))| {
            let (j0, j1, s) = ty[y];
            let (r0, r1) = (&vectors[j0], &vectors[j1]);
            for (x, (u, v)) in ur.iter_mut().zip(vr.iter_mut()).enumerate() {
                let (i0, i1, t) = tx[x];
                let lerp = |p: f32, q: f32, t: f32| p + t * (q - p);
                let top = (lerp(r0[i0].0, r0[i1].0, t), lerp(r0[i0].1, r0[i1].1, t));
                let bot = (lerp(r1[i0].0, r1[i1].0, t), lerp(r1[i0].1, r1[i1].1, t));
                *u = lerp(top.0, bot.0, s);
                *v = lerp(top.1, bot.1, s);
            }
        });
    f
}

/// Per sample of an axis: the two blocks it reads and the weight of the
/// second. Without smoothing, its cell's block alone; with it, the
/// neighbouring block centres it lies between.
fn axis_table(
    n: usize,
    side: usize,
    blocks: &[(usize, usize)],
    smooth: bool,
) -> Vec<(usize, usize, f32)> {
    if !smooth {
        return (0..n).map(|x| (x / side, x / side, 0.0)).collect();
    }
    let centres: Vec<f32> = blocks
        .iter()
        .map(|&(o, len)| o as f32 + (len - 1) as f32 * 0.5)
        .collect();
    let last = centres.len() - 1;
    let mut k = 0;
    (0..n)
        .map(|x| {
            let x = x as f32;
            if x <= centres[0] {
                return (0, 0, 0.0);
            }
            if x >= centres[last] {
                return (last, last, 0.0);
            }
            while centres[k + 1] <= x {
                k += 1;
            }
            (k, k + 1, (x - centres[k]) / (centres[k + 1] - centres[k]))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_ends_flush() {
        assert_eq!(grid(20, 8), vec![(0, 8), (8, 8), (12, 8)]);
        assert_eq!(grid(16, 8), vec![(0, 8), (8, 8)]);
        assert_eq!(grid(5, 8), vec![(0, 5)]);
        assert_eq!(grid(1, 8), vec![(0, 1)]);
    }

    #[test]
    fn padding_repeats_edges() {
        let b = Plane::from_fn(3, 2, |x, y| (x + 10 * y) as f32);
        let p = Padded::new(&b, 2);
        assert_eq!(p.row(-2, -2, 7), &[0.0, 0.0, 0.0, 1.0, 2.0, 2.0, 2.0]);
        assert_eq!(p.row(-1, 3, 4), &[10.0, 10.0, 11.0, 12.0]);
    }

    #[test]
    fn row_cost_matches_the_plain_sum() {
        let a: Vec<f32> = (0..13).map(|i| i as f32 * 0.25).collect();
        let b: Vec<f32> = (0..13).map(|i| (i * i) as f32 * 0.125).collect();
        let sad: f32 = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum();
        let sq: f32 = a.iter().zip(&b).map(|(x, y)| (x - y) * (x - y)).sum();
        assert!((row_cost::<Sad>(&a, &b) - sad).abs() < 1e-4);
        assert!((row_cost::<Sq>(&a, &b) - sq).abs() < 1e-3);
    }

    #[test]
    fn smooth_table_interpolates_between_centres() {
        let t = axis_table(20, 8, &grid(20, 8), true);
        // Centres 3.5, 11.5, 15.5.
        assert_eq!(t[0], (0, 0, 0.0));
        assert_eq!(t[7], (0, 1, 3.5 / 8.0));
        assert_eq!(t[13], (1, 2, 1.5 / 4.0));
        assert_eq!(t[19], (2, 2, 0.0));
        let t = axis_table(20, 8, &grid(20, 8), false);
        assert_eq!(t[19], (2, 2, 0.0));
        assert_eq!(t[15], (1, 1, 0.0));
    }

    #[test]
    fn integer_shift_of_a_pattern() {
        let a = Plane::from_fn(48, 40, |x, y| {
            ((x as f32 * 0.7).sin() * (y as f32 * 0.45).cos() + 1.0) * 0.5
        });
        // B(x) = A(x - (3, -2)), so A(x) = B(x + (3, -2)).
        let b = Plane::from_fn(48, 40, |x, y| a.get_clamped(x as isize - 3, y as isize + 2));
        let p = Params {
            subpel: Subpel::None,
            smooth: false,
            ..Params::default()
        };
        let f = flow(&a, &b, &p, None);
        for y in 8..32 {
            for x in 8..40 {
                assert_eq!((f.u.get(x, y), f.v.get(x, y)), (3.0, -2.0), "{x} {y}");
            }
        }
        // Starting around the answer finds it too, with a tiny range.
        let init = Flow::constant(48, 40, 2.6, -2.4);
        let p1 = Params { range: 1, ..p };
        let g = flow(&a, &b, &p1, Some(&init));
        assert_eq!(g.u.get(20, 20), 3.0);
        assert_eq!(g.v.get(20, 20), -2.0);
    }
}
