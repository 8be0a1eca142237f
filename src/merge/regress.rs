//! The one-pass merge: kernel regression of every frame's samples onto the
//! HR grid, as corrections to a base estimate.
//!
//! The base is the current frame interpolated on the model's grid. Each
//! LR sample of each frame is compared with the base where the flow puts
//! it in the current frame (its *residual*, [`residuals`]); the merge
//! then adds to each HR pixel the normalised, kernel-weighted sum of the
//! residuals of the samples near it ([`merge_into`]):
//!
//! `z(X) = base(X) + (sum_i w_i r_i + w_p r_p) / (w_0 + sum_i w_i + w_p)`
//!
//! where `w_i` is the sample's kernel weight ([`super::shape`]) times its
//! flow confidence, `r_p` the previous merged frame warped onto this one
//! minus the base (the dynamic prior) with weight `w_p`, and `w_0` a
//! floor that keeps a pixel no sample reaches at the base. Regressing
//! residuals rather than values lets the kernels be narrow (they only
//! carry what the base lacks), so the merge is exact where a sample falls
//! on an HR pixel and never further from the base than its samples say.
//!
//! The gather form (each HR pixel looks up the samples near the position
//! the flow gives it in each frame) writes each output once, so rows run
//! in parallel without atomics and the result does not depend on the
//! thread count.

use rayon::prelude::*;

use super::shape::Shapes;
use crate::flow::Flow;
use crate::frame::Plane;
use crate::interp::Grid;
use crate::ops::kernel::keys4;
use crate::ops::sample::sample_bicubic;

/// Where LR and HR samples sit relative to each other.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Geometry {
    pub scale: usize,
    pub grid: Grid,
}

impl Geometry {
    /// LR coordinate of HR sample `o`.
    #[inline]
    pub fn lr_of_hr(self, o: usize) -> f32 {
        self.grid.centre(o, self.scale as f64) as f32
    }
}

/// One frame's samples as the merge sees them.
pub struct Source<'a> {
    /// Residuals against the base on the frame's own LR grid ([`residuals`]).
    pub residual: &'a Plane,
    /// Each sample's weight (its flow confidence), on the same grid.
    pub weight: &'a Plane,
    /// Flow from the current frame to this one on the current LR grid.
    pub flow: &'a Flow,
}

/// The previous merged HR plane, with its motion.
pub struct Prior<'a> {
    pub z: &'a Plane,
    /// Flow from the current frame to the previous one (current LR grid).
    pub flow: &'a Flow,
    /// Its confidence on the current LR grid.
    pub confidence: &'a Plane,
    /// The prior's weight at full confidence.
    pub weight: f32,
}

/// `r(j) = y(j) - cur(p_j)`: each sample of `y` against the current LR
/// frame's bicubic interpolant at the position `p_j` the flow `to_cur`
/// (this frame -> current, on this frame's grid) gives it, into `out`
/// (the size of `y`). The base is that interpolant on the HR grid, so a
/// residual is what the base misses at the sample (aliasing, noise).
pub fn residuals(y: &Plane, to_cur: &Flow, cur: &Plane, out: &mut Plane) {
    let w = y.width();
    out.data_mut()
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(j, row)| {
            let (yr, ur, vr) = (y.row(j), to_cur.u.row(j), to_cur.v.row(j));
            for (i, o) in row.iter_mut().enumerate() {
                *o = yr[i] - sample_bicubic(cur, i as f32 + ur[i], j as f32 + vr[i]);
            }
        });
}

/// The merged plane (see the module docs) into `out`, the size of `base`
/// (`scale` times the LR size); `floor` is the constant weight that holds
/// a pixel at the base.
///
/// The work is organised by LR cell: the `scale x scale` HR pixels of LR
/// pixel (i, j) share its footprint and read its flows (the flows are
/// smooth on this scale), and each HR pixel gathers the 2 x 2 samples
/// around its position in each neighbour. The current frame's own samples
/// (the 3 x 3 around the cell) enter with zero residual: the base
/// interpolates them, so they only hold the pixels near them to it. The
/// previous merged plane is read bicubically where the flow puts the pixel.
pub fn merge_into(
    base: &Plane,
    sources: &[Source],
    prior: Option<&Prior>,
    shapes: &Shapes,
    g: Geometry,
    floor: f32,
    out: &mut Plane,
) {
    let (hw, hh) = (base.width(), base.height());
    let (lw, lh) = (shapes.width(), shapes.height());
    let s = g.scale;
    debug_assert_eq!((hw, hh), (lw * s, lh * s));
    if hw == 0 || hh == 0 {
        return;
    }
    // The LR offset of each phase from its cell's LR pixel.
    let offs: Vec<f32> = (0..s).map(|p| g.lr_of_hr(p)).collect();
    let sf = s as f32;
    out.data_mut()
        .par_chunks_mut(hw * s)
        .enumerate()
        .for_each_init(
            || vec![0f32; s * s * lw],
            |own, (j, rows)| {
                own_row(shapes, j, &offs, own);
                let qrow = shapes.row(j);
                for (i, &q) in qrow.iter().enumerate() {
                    // The prior's HR displacement is the same for the
                    // cell's pixels, and so are its bicubic weights.
                    let pcell = prior.and_then(|p| {
                        let wp = p.weight * p.confidence.get(i, j);
                        (wp > 0.0).then(|| {
                            let (du, dv) = (p.flow.u.get(i, j) * sf, p.flow.v.get(i, j) * sf);
                            let (fu, fv) = (du.floor(), dv.floor());
                            let taps = (keys4(du - fu), keys4(dv - fv));
                            (du, dv, fu as isize, fv as isize, taps, wp)
                        })
                    });
                    for (py, &oy) in offs.iter().enumerate() {
                        let yh = j * s + py;
                        let brow = base.row(yh);
                        let orow = &mut rows[py * hw..(py + 1) * hw];
                        for (px, &ox) in offs.iter().enumerate() {
                            let xh = i * s + px;
                            let mut num = 0f32;
                            let mut den = floor + own[(py * s + px) * lw + i];
                            for src in sources {
                                let (du, dv) = (src.flow.u.get(i, j), src.flow.v.get(i, j));
                                let (qx, qy) = (i as f32 + ox + du, j as f32 + oy + dv);
                                gather(src, q, qx, qy, &mut num, &mut den);
                            }
                            if let (Some((du, dv, fu, fv, (wx, wy), wp)), Some(p)) = (pcell, prior)
                            {
                                let (px, py) = (xh as f32 + du, yh as f32 + dv);
                                let inside = px >= -0.5
                                    && py >= -0.5
                                    && px <= hw as f32 - 0.5
                                    && py <= hh as f32 - 0.5;
                                if inside {
                                    let x0 = xh as isize + fu - 1;
                                    let y0 = yh as isize + fv - 1;
                                    let zp = bicubic_at(p.z, x0, y0, &wx, &wy);
                                    num += wp * (zp - brow[xh]);
                                    den += wp;
                                }
                            }
                            orow[xh] = brow[xh] + num / den;
                        }
                    }
                }
            },
        );
}

/// The 4 x 4 taps from (x0, y0) (clamped to the plane) with weights
/// `wx`, `wy`.
#[inline]
fn bicubic_at(p: &Plane, x0: isize, y0: isize, wx: &[f32; 4], wy: &[f32; 4]) -> f32 {
    let (w, h) = (p.width() as isize, p.height() as isize);
    let d = p.data();
    let xs: [usize; 4] = std::array::from_fn(|k| (x0 + k as isize).clamp(0, w - 1) as usize);
    let mut acc = 0.0;
    for (k, &wyk) in wy.iter().enumerate() {
        let yy = (y0 + k as isize).clamp(0, h - 1) as usize;
        let row = &d[yy * w as usize..(yy + 1) * w as usize];
        acc += wyk
            * (wx[0] * row[xs[0]] + wx[1] * row[xs[1]] + wx[2] * row[xs[2]] + wx[3] * row[xs[3]]);
    }
    acc
}

/// The kernel weight of the current frame's own samples (the 3 x 3
/// around each LR pixel of row `j`) at each phase's offset, into `own`
/// (`(py * s + px) * width + i`): per phase and sample a fixed offset, so
/// each is one pass over the row.
fn own_row(shapes: &Shapes, j: usize, offs: &[f32], own: &mut [f32]) {
    let (w, h, s) = (shapes.width(), shapes.height(), offs.len());
    let qrow = shapes.row(j);
    own.fill(0.0);
    for (py, &oy) in offs.iter().enumerate() {
        for (px, &ox) in offs.iter().enumerate() {
            let acc = &mut own[(py * s + px) * w..(py * s + px + 1) * w];
            for m in -1i64..=1 {
                let jj = j as i64 + m;
                if jj < 0 || jj >= h as i64 {
                    continue;
                }
                let dy = m as f32 - oy;
                for n in -1i64..=1 {
                    let dx = n as f32 - ox;
                    let (xx, xy, yy) = (dx * dx, 2.0 * dx * dy, dy * dy);
                    // The pixels whose sample i + n exists.
                    let lo = (-n).max(0) as usize;
                    let hi = (w as i64 - n.max(0)).max(0) as usize;
                    for (a, q) in acc[lo..hi].iter_mut().zip(&qrow[lo..hi]) {
                        let k = (1.0 - (q[0] * xx + q[1] * xy + q[2] * yy)).max(0.0);
                        *a += k * k;
                    }
                }
            }
        }
    }
}

/// Adds the 2 x 2 samples of `src` around LR position (qx, qy) with the
/// footprint `q`.
#[inline]
fn gather(src: &Source, q: [f32; 3], qx: f32, qy: f32, num: &mut f32, den: &mut f32) {
    let (w, h) = (src.residual.width(), src.residual.height());
    // Positions more than a pixel outside the frame have no samples near.
    if !(qx > -1.0 && qy > -1.0 && qx < w as f32 && qy < h as f32) {
        return;
    }
    // Truncation of a positive number is its floor.
    let (x0, y0) = ((qx + 1.0) as usize, (qy + 1.0) as usize);
    let (tx, ty) = (qx + 1.0 - x0 as f32, qy + 1.0 - y0 as f32);
    let (r, c) = (src.residual.data(), src.weight.data());
    // (x0, y0) is one past the left/top sample.
    for (j, dy) in [(y0.wrapping_sub(1), -ty), (y0, 1.0 - ty)] {
        if j >= h {
            continue;
        }
        let (rr, cr) = (&r[j * w..(j + 1) * w], &c[j * w..(j + 1) * w]);
        let (a, b) = (q[0], 2.0 * q[1] * dy);
        let cq = q[2] * dy * dy;
        for (i, dx) in [(x0.wrapping_sub(1), -tx), (x0, 1.0 - tx)] {
            if i >= w {
                continue;
            }
            let t = (a * dx + b) * dx + cq;
            let k = (1.0 - t).max(0.0);
            let wt = k * k * cr[i];
            *num += wt * rr[i];
            *den += wt;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_samples_keep_the_base() {
        let base = Plane::from_fn(8, 6, |x, y| (x * y) as f32);
        let mut out = Plane::new(8, 6);
        let g = Geometry {
            scale: 2,
            grid: Grid::Dec,
        };
        merge_into(
            &base,
            &[],
            None,
            &Shapes::round(4, 3, 0.7),
            g,
            0.01,
            &mut out,
        );
        assert_eq!(out, base);
    }

    #[test]
    fn a_sample_on_a_pixel_sets_it() {
        // One LR sample of residual 10 exactly on HR pixel (2, 2) under
        // dec: that pixel moves by 10 w / (w + floor), its neighbours less.
        let base = Plane::filled(8, 8, 5.0);
        let mut r = Plane::new(4, 4);
        r.set(1, 1, 10.0);
        let weight = Plane::filled(4, 4, 1.0);
        let g = Geometry {
            scale: 2,
            grid: Grid::Dec,
        };
        let still = Flow::zero(4, 4);
        let src = Source {
            residual: &r,
            weight: &weight,
            flow: &still,
        };
        let mut out = Plane::new(8, 8);
        // The current frame's own samples hold the base too: at (2, 2)
        // its sample is on the pixel (weight 1 against the neighbour's 1).
        merge_into(
            &base,
            &[src],
            None,
            &Shapes::round(4, 4, 0.7),
            g,
            1e-4,
            &mut out,
        );
        assert!((out.get(2, 2) - 10.0).abs() < 1e-2, "{}", out.get(2, 2));
        assert!(out.get(3, 2) > 5.0 && out.get(3, 2) < 15.0);
        assert_eq!(out.get(6, 6), 5.0);
    }
}
