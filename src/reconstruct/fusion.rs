//! Fusion of the current frame's interpolation with its warped neighbours:
//! the initial HR estimate of the seed report's scheme (interpolate, warp
//! the neighbours onto the current frame, fuse).

use crate::frame::Plane;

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
    Plane::from_fn(cur.width(), cur.height(), |x, y| {
        let c = cur.get(x, y);
        match mode {
            Fusion::Mean | Fusion::Robust => {
                let (mut num, mut den) = (c, 1.0);
                for (est, conf) in others {
                    let e = est.get(x, y);
                    let mut w = conf.get(x, y);
                    if mode == Fusion::Robust {
                        w *= (-(e - c) * (e - c) * k).exp();
                    }
                    num += w * e;
                    den += w;
                }
                num / den
            }
            Fusion::Median => {
                let mut v = [c, 0.0, 0.0, 0.0, 0.0];
                let mut n = 1;
                for (est, conf) in others.iter().take(4) {
                    if conf.get(x, y) >= 0.5 {
                        v[n] = est.get(x, y);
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
        }
    })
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
