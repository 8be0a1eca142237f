//! The fast resampler: per-axis weight tables, then for each output row a
//! vertical pass (a weighted sum of input rows) and a horizontal pass
//! (a gather along that row). Rows are independent, so they run in
//! parallel and the result is the same for any number of threads.

use rayon::prelude::*;

use super::Method;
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
    /// Weights for resampling `n_in` samples to `n_out` by the factor
    /// `scale` on the centred grid.
    pub fn new(n_in: usize, n_out: usize, scale: f64, method: Method) -> Self {
        let r = method.radius();
        let taps = ((2.0 * r).ceil() as usize).max(1);
        let mut index = Vec::with_capacity(n_out * taps);
        let mut weight = Vec::with_capacity(n_out * taps);
        let last = n_in as i64 - 1;
        for o in 0..n_out {
            let c = (o as f64 + 0.5) / scale - 0.5;
            // The first input sample strictly inside the support.
            let left = (c - r).floor() as i64 + 1;
            let ws: Vec<f64> = (0..taps)
                .map(|k| method.weight(c - (left + k as i64) as f64))
                .collect();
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

    fn at(&self, o: usize) -> (&[u32], &[f32]) {
        let r = o * self.taps..(o + 1) * self.taps;
        (&self.index[r.clone()], &self.weight[r])
    }
}

/// Resamples `src` to `out_w` x `out_h` by the factor `scale`.
pub fn resize(src: &Plane, scale: f64, out_w: usize, out_h: usize, method: Method) -> Plane {
    let (in_w, in_h) = (src.width(), src.height());
    let mut out = Plane::new(out_w, out_h);
    if out_w == 0 || out_h == 0 || in_w == 0 || in_h == 0 {
        return out;
    }
    let tx = WeightTable::new(in_w, out_w, scale, method);
    let ty = WeightTable::new(in_h, out_h, scale, method);
    // Bands of rows share one scratch row; a band is small enough to keep
    // both cores busy on small planes.
    let band = (out_h / 32).clamp(1, 16);
    out.data_mut()
        .par_chunks_mut(out_w * band)
        .enumerate()
        .for_each(|(b, rows)| {
            let mut tmp = vec![0f32; in_w];
            for (i, row) in rows.chunks_exact_mut(out_w).enumerate() {
                let y = b * band + i;
                vertical(src, &ty, y, &mut tmp);
                horizontal(&tmp, &tx, row);
            }
        });
    out
}

/// `tmp[x] = sum_k w_k * src[idx_k][x]` for output row `y`.
fn vertical(src: &Plane, ty: &WeightTable, y: usize, tmp: &mut [f32]) {
    let (idx, w) = ty.at(y);
    tmp.copy_from_slice(src.row(idx[0] as usize));
    tmp.iter_mut().for_each(|v| *v *= w[0]);
    for (&i, &wk) in idx.iter().zip(w).skip(1) {
        if wk == 0.0 {
            continue;
        }
        for (t, &s) in tmp.iter_mut().zip(src.row(i as usize)) {
            *t += wk * s;
        }
    }
}

/// `row[o] = sum_k w_k * tmp[idx_k]` for every output column.
fn horizontal(tmp: &[f32], tx: &WeightTable, row: &mut [f32]) {
    let taps = tx.taps;
    for ((o, idx), w) in row
        .iter_mut()
        .zip(tx.index.chunks_exact(taps))
        .zip(tx.weight.chunks_exact(taps))
    {
        let mut acc = 0f32;
        for (&i, &wk) in idx.iter().zip(w) {
            acc += wk * tmp[i as usize];
        }
        *o = acc;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_has_one_tap_and_replicates() {
        let t = WeightTable::new(3, 6, 2.0, Method::Nearest);
        assert_eq!(t.taps, 1);
        assert_eq!(t.index, vec![0, 0, 1, 1, 2, 2]);
        let t = WeightTable::new(2, 8, 4.0, Method::Nearest);
        assert_eq!(t.index, vec![0, 0, 0, 0, 1, 1, 1, 1]);
    }

    #[test]
    fn bilinear_weights_at_x2() {
        // Output 1 sits at input 0.25: 0.75 of sample 0, 0.25 of sample 1.
        let t = WeightTable::new(4, 8, 2.0, Method::Bilinear);
        assert_eq!(&t.index[2..4], &[0, 1]);
        assert!((t.weight[2] - 0.75).abs() < 1e-7 && (t.weight[3] - 0.25).abs() < 1e-7);
    }

    #[test]
    fn weights_sum_to_one() {
        for m in Method::ALL {
            let t = WeightTable::new(5, 15, 3.0, m);
            for w in t.weight.chunks_exact(t.taps) {
                assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn constant_stays_constant() {
        let p = Plane::filled(7, 5, 100.0);
        for m in Method::ALL {
            let o = resize(&p, 2.0, 14, 10, m);
            assert!(o.data().iter().all(|&v| (v - 100.0).abs() < 1e-3), "{m:?}");
        }
    }
}
