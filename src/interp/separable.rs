//! The fast resampler: per-axis weight tables, then for each output row a
//! vertical pass (a weighted sum of input rows) and a horizontal pass
//! (a gather along that row). Rows are independent, so they run in
//! parallel and the result is the same for any number of threads.

use rayon::prelude::*;

use super::{Grid, Method};
use crate::frame::Plane;

/// For each output coordinate: the clamped input indices and the weights.
#[derive(Clone, Debug)]
pub struct WeightTable {
    /// Taps per output sample.
    pub taps: usize,
    /// `taps` input indices per output sample, clamped to the input.
    pub index: Vec<u32>,
    /// `taps` weights per output sample, summing to one.
    pub weight: Vec<f32>,
}

impl WeightTable {
    /// Weights for upscaling `n_in` samples to `n_out` by the factor
    /// `scale` with `method`, output centres placed by `grid`.
    pub fn new(n_in: usize, n_out: usize, scale: f64, method: Method, grid: Grid) -> Self {
        let r = method.radius();
        let taps = ((2.0 * r).ceil() as usize).max(1);
        Self::build(
            n_in,
            n_out,
            taps,
            r,
            |o| grid.centre(o, scale),
            |d| method.weight(d),
        )
    }

    /// The general table: output `o` is centred at input coordinate
    /// `centre(o)`; its `taps` inputs start at the first one strictly
    /// inside `radius`; weights are `kernel(centre - i)`, normalised to sum
    /// to one; indices are clamped to the input (edge repetition).
    pub fn build(
        n_in: usize,
        n_out: usize,
        taps: usize,
        radius: f64,
        centre: impl Fn(usize) -> f64,
        kernel: impl Fn(f64) -> f64,
    ) -> Self {
        let mut index = Vec::with_capacity(n_out * taps);
        let mut weight = Vec::with_capacity(n_out * taps);
        let last = n_in as i64 - 1;
        let mut ws = vec![0f64; taps];
        for o in 0..n_out {
            let c = centre(o);
            let left = (c - radius).floor() as i64 + 1;
            for (k, w) in ws.iter_mut().enumerate() {
                *w = kernel(c - (left + k as i64) as f64);
            }
            let sum: f64 = ws.iter().sum();
            for (k, w) in ws.iter().enumerate() {
                index.push((left + k as i64).clamp(0, last) as u32);
                weight.push((w / sum) as f32);
            }
        }
        WeightTable {
            taps,
            index,
            weight,
        }
    }

    /// Number of outputs.
    pub fn len(&self) -> usize {
        self.index.len() / self.taps.max(1)
    }

    /// True if the table has no outputs.
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// The transpose: applying it computes the adjoint of applying `self`
    /// (`n_in` is the size of `self`'s input). Rows are padded with zero
    /// weights to the longest one.
    pub fn transpose(&self, n_in: usize) -> WeightTable {
        let mut rows: Vec<Vec<(u32, f32)>> = vec![Vec::new(); n_in];
        for o in 0..self.len() {
            let (idx, w) = self.at(o);
            for (&i, &wk) in idx.iter().zip(w) {
                if wk == 0.0 {
                    continue;
                }
                let row = &mut rows[i as usize];
                match row.iter_mut().find(|(j, _)| *j == o as u32) {
                    Some(e) => e.1 += wk,
                    None => row.push((o as u32, wk)),
                }
            }
        }
        let taps = rows.iter().map(Vec::len).max().unwrap_or(0).max(1);
        let mut index = Vec::with_capacity(n_in * taps);
        let mut weight = Vec::with_capacity(n_in * taps);
        for row in rows {
            let pad = row.first().map_or(0, |e| e.0);
            for k in 0..taps {
                let (i, w) = row.get(k).copied().unwrap_or((pad, 0.0));
                index.push(i);
                weight.push(w);
            }
        }
        WeightTable {
            taps,
            index,
            weight,
        }
    }

    /// Input indices and weights of output `o`.
    pub fn at(&self, o: usize) -> (&[u32], &[f32]) {
        let r = o * self.taps..(o + 1) * self.taps;
        (&self.index[r.clone()], &self.weight[r])
    }
}

/// One phase of an integer-factor horizontal upscale: output `s*i + p`
/// reads input samples `i + offset ..= i + offset + taps - 1`.
struct Phase {
    offset: isize,
    weight: Vec<f32>,
}

/// Polyphase form of a horizontal table: with an integer factor every
/// output of phase `p` has the same weights, so each phase is a short
/// convolution over contiguous input that the compiler vectorises.
/// `None` when the factor is not an integer.
fn phases(
    table: &WeightTable,
    scale: f64,
    method: Method,
    grid: Grid,
) -> Option<(usize, Vec<Phase>)> {
    let s = scale as usize;
    if s as f64 != scale || s == 0 {
        return None;
    }
    let n_out = table.index.len() / table.taps;
    let phases = (0..s)
        .map(|p| {
            // Output s*i + p is centred at i + c in input coordinates, and
            // its first tap is i + offset, as in `WeightTable::new`.
            let c = grid.centre(p, scale);
            let offset = (c - method.radius()).floor() as isize + 1;
            // The weights of an interior output of this phase: exactly the
            // table's (same arithmetic, same normalisation).
            let o = ((n_out / s / 2) * s + p).min(n_out.saturating_sub(1));
            Phase {
                offset,
                weight: table.at(o).1.to_vec(),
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
    let (in_w, in_h) = (src.width(), src.height());
    if out_w == 0 || out_h == 0 || in_w == 0 || in_h == 0 {
        return Plane::new(out_w, out_h);
    }
    let tx = WeightTable::new(in_w, out_w, scale, method, grid);
    let ty = WeightTable::new(in_h, out_h, scale, method, grid);
    let ph = phases(&tx, scale, method, grid);
    apply_with(src, &tx, &ty, ph)
}

/// Applies separable tables: `out = Ty * src * Tx^T` (rows through `tx`,
/// columns through `ty`), any sizes, in parallel over rows.
pub fn apply(src: &Plane, tx: &WeightTable, ty: &WeightTable) -> Plane {
    apply_with(src, tx, ty, None)
}

fn apply_with(
    src: &Plane,
    tx: &WeightTable,
    ty: &WeightTable,
    phases: Option<(usize, Vec<Phase>)>,
) -> Plane {
    let (in_w, in_h) = (src.width(), src.height());
    let (out_w, out_h) = (tx.len(), ty.len());
    let mut out = Plane::new(out_w, out_h);
    if out_w == 0 || out_h == 0 || in_w == 0 || in_h == 0 {
        return out;
    }

    let mut mid = Plane::new(out_w, in_h);
    let band = (in_h / 32).clamp(1, 16);
    match phases {
        Some((s, ph)) => {
            let pad = tx.taps + 1;
            mid.data_mut()
                .par_chunks_mut(out_w * band)
                .enumerate()
                .for_each(|(b, rows)| {
                    let mut padded = vec![0f32; in_w + 2 * pad + s];
                    let mut acc = vec![0f32; out_w.div_ceil(s)];
                    for (i, row) in rows.chunks_exact_mut(out_w).enumerate() {
                        horizontal_polyphase(
                            src.row(b * band + i),
                            s,
                            &ph,
                            pad,
                            &mut padded,
                            &mut acc,
                            row,
                        );
                    }
                });
        }
        None => {
            mid.data_mut()
                .par_chunks_mut(out_w * band)
                .enumerate()
                .for_each(|(b, rows)| {
                    for (i, row) in rows.chunks_exact_mut(out_w).enumerate() {
                        horizontal(src.row(b * band + i), tx, row);
                    }
                });
        }
    }

    let band = (out_h / 32).clamp(1, 16);
    out.data_mut()
        .par_chunks_mut(out_w * band)
        .enumerate()
        .for_each(|(b, rows)| {
            for (i, row) in rows.chunks_exact_mut(out_w).enumerate() {
                vertical(&mid, ty, b * band + i, row);
            }
        });
    out
}

/// `row[x] = sum_k w_k * src[idx_k][x]` for output row `y`.
fn vertical(src: &Plane, ty: &WeightTable, y: usize, row: &mut [f32]) {
    let (idx, w) = ty.at(y);
    row.fill(0.0);
    for (&i, &wk) in idx.iter().zip(w) {
        for (t, &s) in row.iter_mut().zip(src.row(i as usize)) {
            *t += wk * s;
        }
    }
}

/// `row[o] = sum_k w_k * line[idx_k]` for every output column.
fn horizontal(line: &[f32], tx: &WeightTable, row: &mut [f32]) {
    let taps = tx.taps;
    for ((o, idx), w) in row
        .iter_mut()
        .zip(tx.index.chunks_exact(taps))
        .zip(tx.weight.chunks_exact(taps))
    {
        let mut acc = 0f32;
        for (&i, &wk) in idx.iter().zip(w) {
            acc += wk * line[i as usize];
        }
        *o = acc;
    }
}

/// The same sums as [`horizontal`], phase by phase over an edge-padded copy
/// of the line (padding by repetition is the table's index clamping).
fn horizontal_polyphase(
    line: &[f32],
    s: usize,
    phases: &[Phase],
    pad: usize,
    padded: &mut [f32],
    acc: &mut [f32],
    row: &mut [f32],
) {
    let n = line.len();
    let (first, last) = (line[0], line[n - 1]);
    padded[..pad].fill(first);
    padded[pad..pad + n].copy_from_slice(line);
    padded[pad + n..].fill(last);
    let count = row.len().div_ceil(s);
    for (p, ph) in phases.iter().enumerate() {
        // A row shorter than the factor (the chroma of a 1-wide 4:2:0
        // frame at x4) has no output at all in its last phases.
        let outs = row.len().saturating_sub(p).div_ceil(s).min(count);
        let acc = &mut acc[..outs];
        acc.fill(0.0);
        let base = (pad as isize + ph.offset) as usize;
        for (k, &wk) in ph.weight.iter().enumerate() {
            let src = &padded[base + k..base + k + outs];
            for (a, &v) in acc.iter_mut().zip(src) {
                *a += wk * v;
            }
        }
        for (i, &a) in acc.iter().enumerate() {
            row[i * s + p] = a;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_has_one_tap_and_replicates() {
        let t = WeightTable::new(3, 6, 2.0, Method::Nearest, Grid::Centred);
        assert_eq!(t.taps, 1);
        assert_eq!(t.index, vec![0, 0, 1, 1, 2, 2]);
        let t = WeightTable::new(2, 8, 4.0, Method::Nearest, Grid::Centred);
        assert_eq!(t.index, vec![0, 0, 0, 0, 1, 1, 1, 1]);
    }

    #[test]
    fn bilinear_weights_at_x2() {
        // Output 1 sits at input 0.25: 0.75 of sample 0, 0.25 of sample 1.
        let t = WeightTable::new(4, 8, 2.0, Method::Bilinear, Grid::Centred);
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
    fn transpose_is_the_adjoint() {
        // <T a, b> == <a, T^t b> for a stretched (downscaling) table.
        let t = WeightTable::build(
            11,
            5,
            9,
            4.0,
            |o| (o as f64 + 0.5) * 2.0 - 0.5,
            |d| crate::interp::kernel::keys(d / 2.0, -0.5),
        );
        let tt = t.transpose(11);
        let a: Vec<f32> = (0..11).map(|i| (i * i % 7) as f32 - 3.0).collect();
        let b: Vec<f32> = (0..5).map(|i| i as f32 * 0.5 + 1.0).collect();
        let ta: Vec<f32> = (0..5)
            .map(|o| {
                t.at(o)
                    .0
                    .iter()
                    .zip(t.at(o).1)
                    .map(|(&i, &w)| w * a[i as usize])
                    .sum()
            })
            .collect();
        let ttb: Vec<f32> = (0..11)
            .map(|i| {
                tt.at(i)
                    .0
                    .iter()
                    .zip(tt.at(i).1)
                    .map(|(&o, &w)| w * b[o as usize])
                    .sum()
            })
            .collect();
        let lhs: f32 = ta.iter().zip(&b).map(|(x, y)| x * y).sum();
        let rhs: f32 = a.iter().zip(&ttb).map(|(x, y)| x * y).sum();
        assert!((lhs - rhs).abs() < 1e-4, "{lhs} vs {rhs}");
    }

    #[test]
    fn weights_sum_to_one() {
        for m in Method::ALL {
            let t = WeightTable::new(5, 15, 3.0, m, Grid::Centred);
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
