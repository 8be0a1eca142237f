//! Fusion of the current frame's interpolation with its warped neighbours:
//! the initial HR estimate of the seed report's scheme (interpolate, warp
//! the neighbours onto the current frame, fuse).

use rayon::prelude::*;

use crate::frame::Plane;
use crate::ops::exp::exp_in_place;

/// How warped estimates are combined.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Fusion {
    /// Confidence-weighted mean.
    Mean,
    /// Per-pixel median of the confident estimates.
    Median,
    /// Weighted mean whose weights also fall with the distance from the
    /// current frame's own estimate (rejects ghosts from bad registration).
    Robust,
}

impl std::str::FromStr for Fusion {
    type Err = crate::Error;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "mean" => Ok(Fusion::Mean),
            "median" => Ok(Fusion::Median),
            "robust" => Ok(Fusion::Robust),
            _ => Err(crate::Error::InvalidArgument(format!(
                "fusion {s:?}: expected mean, median or robust"
            ))),
        }
    }
}

/// Fuses `cur` with `others` (estimate, confidence in `[0, 1]`); the
/// current frame always has weight 1. `peak` is the depth's largest code;
/// `robust_sigma` (codes at 8 bit) scales the robust similarity weight.
pub fn fuse(
    cur: &Plane,
    others: &[(Plane, Plane)],
    mode: Fusion,
    peak: f32,
    robust_sigma: f32,
) -> Plane {
    let sigma = robust_sigma * peak / 255.0;
    let k = 1.0 / (2.0 * sigma * sigma);
    let (w, h) = (cur.width(), cur.height());
    for (est, conf) in others {
        assert!(
            est.width() == w && est.height() == h && conf.width() == w && conf.height() == h,
            "estimates and confidences of the current frame's size"
        );
    }
    let mut out = Plane::new(w, h);
    // Rows in parallel: each pixel is its own.
    out.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(y, row)| {
            let theirs: Vec<(&[f32], &[f32])> =
                others.iter().map(|(e, c)| (e.row(y), c.row(y))).collect();
            // The robust similarity of each estimate, a row at a time (the
            // exponentials in vectors, with `f32::exp`'s bits).
            let similar: Vec<Vec<f32>> = match mode {
                Fusion::Robust => theirs
                    .iter()
                    .map(|&(est, _)| {
                        let mut t: Vec<f32> = est
                            .iter()
                            .zip(cur.row(y))
                            .map(|(&e, &c)| -(e - c) * (e - c) * k)
                            .collect();
                        exp_in_place(&mut t);
                        t
                    })
                    .collect(),
                _ => Vec::new(),
            };
            for (x, (o, &c)) in row.iter_mut().zip(cur.row(y)).enumerate() {
                *o = match mode {
                    Fusion::Mean | Fusion::Robust => {
                        let (mut num, mut den) = (c, 1.0);
                        for (i, &(est, conf)) in theirs.iter().enumerate() {
                            let e = est[x];
                            let mut w = conf[x];
                            if mode == Fusion::Robust {
                                w *= similar[i][x];
                            }
                            num += w * e;
                            den += w;
                        }
                        num / den
                    }
                    Fusion::Median => {
                        let mut v = [c, 0.0, 0.0, 0.0, 0.0];
                        let mut n = 1;
                        for &(est, conf) in theirs.iter().take(4) {
                            if conf[x] >= 0.5 {
                                v[n] = est[x];
                                n += 1;
                            }
                        }
                        let s = &mut v[..n];
                        s.sort_by(f32::total_cmp);
                        if n % 2 == 1 {
                            s[n / 2]
                        } else {
                            0.5 * (s[n / 2 - 1] + s[n / 2])
                        }
                    }
                };
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_warps_fuse_to_the_truth() {
        let truth = Plane::from_fn(8, 6, |x, y| (x * 10 + y) as f32);
        let ones = Plane::filled(8, 6, 1.0);
        for mode in [Fusion::Mean, Fusion::Median, Fusion::Robust] {
            let f = fuse(
                &truth,
                &[(truth.clone(), ones.clone()), (truth.clone(), ones.clone())],
                mode,
                255.0,
                8.0,
            );
            assert_eq!(f, truth, "{mode:?}");
        }
    }

    #[test]
    fn rows_fuse_as_each_pixel_alone() {
        // The definition pixel by pixel, on a plane of many rows, with
        // three estimates of mixed confidence.
        let (w, h) = (37, 23);
        let wave = |k: f32, a: f32| {
            Plane::from_fn(w, h, move |x, y| {
                a + 30.0 * ((x * 3 + y * 7) as f32 * k).sin()
            })
        };
        let cur = wave(0.11, 120.0);
        let others: Vec<(Plane, Plane)> = (0..3)
            .map(|i| {
                let conf = Plane::from_fn(w, h, |x, y| ((x + y * 5 + i) % 7) as f32 / 6.0);
                (wave(0.13 + 0.02 * i as f32, 118.0 + i as f32), conf)
            })
            .collect();
        let k = 1.0 / (2.0 * 8.0f32 * 8.0);
        for mode in [Fusion::Mean, Fusion::Median, Fusion::Robust] {
            let got = fuse(&cur, &others, mode, 255.0, 8.0);
            for y in 0..h {
                for x in 0..w {
                    let c = cur.get(x, y);
                    let want = if mode == Fusion::Median {
                        let mut v = vec![c];
                        v.extend(
                            others
                                .iter()
                                .filter(|o| o.1.get(x, y) >= 0.5)
                                .map(|o| o.0.get(x, y)),
                        );
                        v.sort_by(f32::total_cmp);
                        let n = v.len();
                        if n % 2 == 1 {
                            v[n / 2]
                        } else {
                            0.5 * (v[n / 2 - 1] + v[n / 2])
                        }
                    } else {
                        let (mut num, mut den) = (c, 1.0);
                        for (est, conf) in &others {
                            let e = est.get(x, y);
                            let mut wt = conf.get(x, y);
                            if mode == Fusion::Robust {
                                wt *= (-(e - c) * (e - c) * k).exp();
                            }
                            num += wt * e;
                            den += wt;
                        }
                        num / den
                    };
                    assert_eq!(
                        got.get(x, y).to_bits(),
                        want.to_bits(),
                        "{mode:?} at {x},{y}"
                    );
                }
            }
        }
    }

    #[test]
    fn modes_differ_on_an_outlier() {
        let cur = Plane::filled(1, 1, 100.0);
        let ok = Plane::filled(1, 1, 104.0);
        let ghost = Plane::filled(1, 1, 200.0);
        let one = Plane::filled(1, 1, 1.0);
        let others = [(ok, one.clone()), (ghost, one.clone())];
        let mean = fuse(&cur, &others, Fusion::Mean, 255.0, 8.0).get(0, 0);
        let median = fuse(&cur, &others, Fusion::Median, 255.0, 8.0).get(0, 0);
        let robust = fuse(&cur, &others, Fusion::Robust, 255.0, 8.0).get(0, 0);
        assert!((mean - 134.666).abs() < 0.01);
        assert_eq!(median, 104.0);
        assert!(robust > 100.0 && robust < 104.0, "{robust}");
        // Zero confidence is ignored.
        let zero = Plane::filled(1, 1, 0.0);
        let f = fuse(
            &cur,
            &[(Plane::filled(1, 1, 7.0), zero)],
            Fusion::Mean,
            255.0,
            8.0,
        );
        assert_eq!(f.get(0, 0), 100.0);
    }
}
