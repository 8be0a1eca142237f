//! Dense Inverse Search after Kroeger, Timofte, Dai and Van Gool (ECCV 2016).
//!
//! On each level of a pyramid (ratio 0.5), coarsest first:
//!
//! 1. a grid of overlapping square patches of A (side [`Params::patch`],
//!    spaced [`Params::stride`], the last row and column flush with the
//!    frame edge so every pixel is covered) is searched for in B by
//!    inverse-compositional Gauss-Newton: the template's gradients and its
//!    2x2 Hessian are computed once per patch, each iteration samples B
//!    at the patch translated by the current displacement (bicubic or
//!    bilinear; every pixel of the patch shares the fractional offset, so
//!    the interpolation weights are computed once per iteration) and
//!    solves for the increment. A patch starts from the coarser level's
//!    dense flow at its centre, and falls back to that start if it wanders
//!    further than a patch side from it;
//! 2. densification: each pixel's flow is the average of the
//!    displacements of the patches covering it, weighted by
//!    `1 / max(eps, |B(x + u_i) - A(x)|)`, the patch's photometric residual
//!    at that pixel;
//! 3. optionally a short variational refinement
//!    ([`super::variational::refine`]).
//!
//! Patches are independent and the densification visits them in a fixed
//! order, so the result does not depend on the number of threads.

use rayon::prelude::*;

use super::pyramid;
use super::{Flow, variational};
use crate::frame::Plane;
use crate::ops::gradient::gradient_into;
use crate::ops::kernel::{keys4, linear2};
use crate::ops::local;
use crate::ops::sample::{has_avx2, sample_bilinear};

/// DIS parameters; intensities are in `[0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Patch side in pixels (clipped to the level size on tiny levels).
    pub patch: usize,
    /// Spacing of the patch grid; below `patch` the patches overlap.
    pub stride: usize,
    /// The pyramid (ratio 0.5) stops before a side drops below this; the
    /// coarsest level is where the search starts.
    pub min_size: usize,
    /// Finest level searched (0 = full resolution, the paper's `theta_ss`);
    /// the flow of a coarser finest level is upsampled to full size.
    pub finest: usize,
    /// Gauss-Newton iterations per patch at most.
    pub iters: usize,
    /// A patch stops iterating once its update is shorter than this (px).
    pub min_update: f32,
    /// Tikhonov damping added to the patch Hessian's diagonal, per patch
    /// pixel (unit-range intensity squared per pixel squared): keeps flat
    /// and edge-only patches finite and near their initial guess.
    pub damping: f32,
    /// Floor of the photometric residual in the densification weights
    /// `1 / max(eps, |residual|)` (the paper's 1 on 8-bit codes is 1/255).
    pub eps: f32,
    /// Bicubic (Keys) sampling of B in the search; bilinear if false.
    pub bicubic: bool,
    /// Variational refinement after each level's densification: warps
    /// (outer iterations, 0 disables the refinement) ...
    pub refine_outer: usize,
    /// ... SOR sweeps per warp ...
    pub refine_sor: usize,
    /// ... smoothness weight ...
    pub refine_alpha: f32,
    /// ... gradient-constancy weight ...
    pub refine_gamma: f32,
    /// ... and 5x5 median filtering of the flow after each warp.
    pub refine_median: bool,
}

impl Default for Params {
    fn default() -> Self {
        // Tuned with flow::synth views (scale 2) of carphone and castel:
        // the damping is what keeps low-contrast patches (a blown-out
        // window, faint aliased texture) at the coarser level's flow; less
        // of it lets them wander by 1-3 px, more slows textured patches.
        // A 5x5 median in the refinement helps a little (about 10%) but
        // doubles the time.
        Params {
            patch: 8,
            stride: 4,
            min_size: 16,
            finest: 0,
            iters: 16,
            min_update: 0.01,
            damping: 1e-2,
            eps: 1.0 / 255.0,
            bicubic: true,
            refine_outer: 2,
            refine_sor: 10,
            refine_alpha: 0.03,
            refine_gamma: 0.1,
            refine_median: false,
        }
    }
}

/// Flow from `a` to `b` (unit-range planes of one size), optionally
/// starting from `init` (resized to the coarsest level).
pub fn flow(a: &Plane, b: &Plane, p: &Params, init: Option<&Flow>) -> Flow {
    let (width, height) = (a.width(), a.height());
    if width == 0 || height == 0 {
        return Flow::zero(width, height);
    }
    let mut out = Flow::default();
    let pb = pyramid_of(b, p);
    flow_on(
        &Analysis::new(a, p),
        &pb,
        p,
        init,
        &mut Search::default(),
        &mut out,
    );
    out
}

/// Flows `a -> b` and `b -> a` (as two calls of [`flow`] without `init`),
/// each frame analysed once for both, the two searches side by side.
pub fn pair(a: &Plane, b: &Plane, p: &Params) -> (Flow, Flow) {
    pair_with(a, b, p, &mut PairBuffers::default())
}

/// The buffers of [`pair_with`]: the two frames' analyses and the two
/// searches, kept from pair to pair.
#[derive(Default)]
pub struct PairBuffers {
    a: Analysis,
    b: Analysis,
    search: PairSearch,
}

/// [`pair`] in the buffers `s` (the same flows): a video's pairs have one
/// size, so after the first the analyses and the searches allocate
/// nothing; the refinement's buffers live for one search.
pub fn pair_with(a: &Plane, b: &Plane, p: &Params, s: &mut PairBuffers) -> (Flow, Flow) {
    let (width, height) = (a.width(), a.height());
    if width == 0 || height == 0 {
        return (Flow::zero(width, height), Flow::zero(width, height));
    }
    let PairBuffers {
        a: aa,
        b: ab,
        search,
    } = s;
    rayon::join(|| aa.update(a, p), || ab.update(b, p));
    let mut out = (Flow::default(), Flow::default());
    pair_into(aa, ab, p, search, (&mut out.0, &mut out.1));
    out
}

/// [`pair`] of two frames analysed beforehand (with the same `p`): a
/// video's frame is in two pairs, the one from its previous frame and the
/// one to its next, and is analysed once for both.
pub fn pair_of(a: &Analysis, b: &Analysis, p: &Params) -> (Flow, Flow) {
    let mut out = (Flow::default(), Flow::default());
    pair_into(
        a,
        b,
        p,
        &mut PairSearch::default(),
        (&mut out.0, &mut out.1),
    );
    out
}

/// [`pair_of`] into `ab` and `ba`, in the buffers `s`: flows and buffers
/// kept from frame to frame (a video's pairs have one size, so its steady
/// state allocates nothing).
pub fn pair_into(
    a: &Analysis,
    b: &Analysis,
    p: &Params,
    s: &mut PairSearch,
    (ab, ba): (&mut Flow, &mut Flow),
) {
    let (width, height) = (a.levels[0].width(), a.levels[0].height());
    if width == 0 || height == 0 {
        for f in [ab, ba] {
            f.reshape(width, height);
        }
        return;
    }
    debug_assert_eq!(a.levels.len(), b.levels.len(), "frames of one size");
    let PairSearch(sab, sba) = s;
    rayon::join(
        || flow_on(a, &b.levels, p, None, sab, ab),
        || flow_on(b, &a.levels, p, None, sba, ba),
    );
}

/// A frame as DIS searches from and in it: its pyramid (ratio 0.5) and,
/// on the levels searched, each level's gradients (the template side of
/// a search).
#[derive(Default)]
pub struct Analysis {
    levels: Vec<Plane>,
    /// Per level, `None` below the finest level searched.
    gradients: Vec<Option<(Plane, Plane)>>,
    /// The pyramid's buffers.
    pyramid: pyramid::Buffers,
}

impl Analysis {
    /// The analysis of a unit-range plane for searches with `p`.
    pub fn new(a: &Plane, p: &Params) -> Self {
        let mut an = Analysis::default();
        an.update(a, p);
        an
    }

    /// Makes this the analysis of `a` in the memory it holds: a video's
    /// frames, analysed one after another, share two analyses' memory.
    pub fn update(&mut self, a: &Plane, p: &Params) {
        pyramid::build_into(
            a,
            (0.5, p.min_size.max(1), 64),
            &mut self.levels,
            &mut self.pyramid,
        );
        let finest = p.finest.min(self.levels.len() - 1);
        let n = self.levels.len();
        self.gradients.resize_with(n, || None);
        for (l, (level, g)) in self.levels.iter().zip(&mut self.gradients).enumerate() {
            if l < finest {
                *g = None;
                continue;
            }
            let (dx, dy) = g.get_or_insert_with(Default::default);
            gradient_into(level, dx, dy);
        }
    }
}

/// The search pyramid of a frame.
fn pyramid_of(a: &Plane, p: &Params) -> Vec<Plane> {
    pyramid::build(a, 0.5, p.min_size.max(1), 64)
}

/// The buffers of the two searches of a pair ([`pair_into`]).
#[derive(Default)]
pub struct PairSearch(Search, Search);

/// The buffers of one search ([`flow_on`]), per level of the pyramid.
#[derive(Default)]
struct Search {
    levels: Vec<LevelSearch>,
}

/// One level's buffers: the flow its search starts from and its result,
/// the patch origins along each axis, the patch rows' results.
#[derive(Default)]
struct LevelSearch {
    start: Flow,
    out: Flow,
    xs: Vec<usize>,
    ys: Vec<usize>,
    rows: Vec<PatchRow>,
}

/// [`flow`] from the analysed frame `a` to the pyramid `pb`, into `out`,
/// in the buffers `s`.
fn flow_on(
    a: &Analysis,
    pb: &[Plane],
    p: &Params,
    init: Option<&Flow>,
    s: &mut Search,
    out: &mut Flow,
) {
    let pa = &a.levels;
    let (width, height) = (pa[0].width(), pa[0].height());
    let finest = p.finest.min(pa.len() - 1);
    let vp = variational::Params {
        alpha: p.refine_alpha,
        gamma: p.refine_gamma,
        outer: p.refine_outer,
        inner: 1,
        sor: p.refine_sor,
        median: p.refine_median,
        ..variational::Params::default()
    };
    s.levels.resize_with(pa.len(), Default::default);
    // The refinement's buffers, for this search's levels only: kept from
    // search to search (per level) they held 190 MB more at 640x480 and
    // measured no faster (malloc hands back memory just freed, still in
    // cache).
    let mut refine = variational::Scratch::default();
    let coarsest = pa.len() - 1;
    for l in (finest..=coarsest).rev() {
        let (la, lb) = (&pa[l], &pb[l]);
        let (lw, lh) = (la.width(), la.height());
        let (this, coarser) = s.levels.split_at_mut(l + 1);
        let this = &mut this[l];
        // The start: the coarser level's result at this level's size, or
        // `init` at the coarsest, or zero.
        match coarser.first().filter(|_| l < coarsest) {
            Some(c) if (c.out.width(), c.out.height()) == (lw, lh) => this.start.copy_from(&c.out),
            Some(c) => c.out.resized_into(lw, lh, &mut this.start),
            None => match init {
                Some(f) => f.resized_into(lw, lh, &mut this.start),
                None => {
                    this.start.reshape(lw, lh);
                    this.start.u.data_mut().fill(0.0);
                    this.start.v.data_mut().fill(0.0);
                }
            },
        }
        let (ax, ay) = a.gradients[l]
            .as_ref()
            .expect("the analysis has the searched levels' gradients");
        level(la, (ax, ay), lb, p, this);
        if p.refine_outer > 0 {
            let grad = Some((ax, ay));
            variational::refine_with(la, lb, &mut this.out, &vp, grad, &mut refine);
        }
    }
    let w = &s.levels[finest].out;
    if (w.width(), w.height()) != (width, height) {
        w.resized_into(width, height, out);
    } else {
        out.copy_from(w);
    }
}

/// Patch origins along one axis of length `len`: every `stride` from 0,
/// the last flush with the end, into `v`; and the patch side (`patch`
/// clipped).
fn grid_into(len: usize, patch: usize, stride: usize, v: &mut Vec<usize>) -> usize {
    let side = patch.clamp(1, len);
    let stride = stride.max(1);
    v.clear();
    v.extend((0..=len - side).step_by(stride));
    if *v.last().expect("0 is in the grid") != len - side {
        v.push(len - side);
    }
    side
}

/// One row of patches: each one's displacement, and its densification
/// weights at its pixels (patch after patch, row-major).
type PatchRow = (Vec<(f32, f32)>, Vec<f32>);

/// One level: patch search initialised from `s.start`, then
/// densification (`a`'s gradients `(ax, ay)`), into `s.out`.
fn level(a: &Plane, (ax, ay): (&Plane, &Plane), b: &Plane, p: &Params, s: &mut LevelSearch) {
    let (width, height) = (a.width(), a.height());
    let LevelSearch {
        start: prev,
        out,
        xs,
        ys,
        rows,
    } = s;
    let pw = grid_into(width, p.patch, p.stride, xs);
    let ph = grid_into(height, p.patch, p.stride, ys);
    let (xs, ys, prev) = (&*xs, &*ys, &*prev);
    let n = pw * ph;
    // Per patch row: the displacement of each patch and its densification
    // weight at each of its pixels.
    rows.resize_with(ys.len(), Default::default);
    rows.par_iter_mut().zip(ys).for_each(|(row, &y0)| {
        let of = PatchRowOf {
            a,
            ax,
            ay,
            b,
            prev,
            p,
            xs,
            pw,
            ph,
        };
        with_scratch(|s| {
            #[cfg(target_arch = "x86_64")]
            if has_avx2() {
                // SAFETY: the CPU has AVX2.
                return unsafe { of.make_avx2(y0, s, row) };
            }
            of.make(y0, s, row)
        })
    });
    let rows = &*rows;
    out.copy_from(prev);
    out.u
        .data_mut()
        .par_chunks_mut(width)
        .zip(out.v.data_mut().par_chunks_mut(width))
        .enumerate()
        .for_each(|(y, (ur, vr))| {
            with_scratch(|s| {
                let Scratch { su, sv, sw, .. } = s;
                for v in [&mut *su, &mut *sv, &mut *sw] {
                    v.clear();
                    v.resize(width, 0.0);
                }
                for (&y0, (disp, wgt)) in ys.iter().zip(rows) {
                    if y < y0 || y >= y0 + ph {
                        continue;
                    }
                    let j = y - y0;
                    for (k, (&x0, &(du, dv))) in xs.iter().zip(disp).enumerate() {
                        let wr = &wgt[k * n + j * pw..k * n + (j + 1) * pw];
                        for (i, &wv) in wr.iter().enumerate() {
                            su[x0 + i] += wv * du;
                            sv[x0 + i] += wv * dv;
                            sw[x0 + i] += wv;
                        }
                    }
                }
                for x in 0..width {
                    if sw[x] > 0.0 {
                        ur[x] = su[x] / sw[x];
                        vr[x] = sv[x] / sw[x];
                    }
                }
            })
        });
}

/// What the search of one row of patches reads.
struct PatchRowOf<'a> {
    a: &'a Plane,
    ax: &'a Plane,
    ay: &'a Plane,
    b: &'a Plane,
    prev: &'a Flow,
    p: &'a Params,
    xs: &'a [usize],
    pw: usize,
    ph: usize,
}

impl PatchRowOf<'_> {
    /// The row of patches from `y0` into `row`: each one's displacement
    /// and its densification weights (`s` the sampler's buffers).
    #[inline(always)]
    fn make(&self, y0: usize, s: &mut Scratch, row: &mut PatchRow) {
        let PatchRowOf {
            a,
            ax,
            ay,
            b,
            prev,
            p,
            xs,
            pw,
            ph,
        } = *self;
        let n = pw * ph;
        s.fit(pw, ph);
        let (disp, wgt) = row;
        disp.clear();
        // Every weight is written below.
        wgt.resize(xs.len() * n, 0.0);
        for (k, &x0) in xs.iter().enumerate() {
            let cx = x0 as f32 + (pw - 1) as f32 * 0.5;
            let cy = y0 as f32 + (ph - 1) as f32 * 0.5;
            let start = (
                sample_bilinear(&prev.u, cx, cy),
                sample_bilinear(&prev.v, cx, cy),
            );
            let patch = Patch::new(a, ax, ay, x0, y0, pw, ph, p.damping);
            // The residual at the final displacement: the search's last
            // sample if it was taken there.
            let (d, sampled) = patch.search(b, start, p, s);
            if !sampled {
                sample_patch(b, x0, y0, pw, ph, d, p.bicubic, s);
            }
            let rows = wgt[k * n..(k + 1) * n].chunks_exact_mut(pw);
            for (j, (o, out)) in rows.zip(s.out.chunks_exact(pw)).enumerate() {
                for ((o, &sv), &tv) in o.iter_mut().zip(out).zip(patch.row(j).0) {
                    *o = 1.0 / (sv - tv).abs().max(p.eps);
                }
            }
            disp.push(d);
        }
    }

    /// [`PatchRowOf::make`] compiled for AVX2: the same code, so the same
    /// bits (Rust never fuses a multiply and an add on its own), a patch
    /// row in one vector where SSE took two.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn make_avx2(&self, y0: usize, s: &mut Scratch, row: &mut PatchRow) {
        self.make(y0, s, row)
    }
}

/// Per-thread buffers: the patch sampler's, and a densified row's sums.
#[derive(Default)]
struct Scratch {
    /// The sampled patch of B.
    out: Vec<f32>,
    /// Horizontally filtered rows.
    tmp: Vec<f32>,
    /// A row's weighted displacements and weights.
    su: Vec<f32>,
    sv: Vec<f32>,
    sw: Vec<f32>,
}

impl Scratch {
    #[cfg(test)]
    fn new(pw: usize, ph: usize) -> Self {
        let mut s = Scratch::default();
        s.fit(pw, ph);
        s
    }

    /// Sizes the sampler's buffers for `pw` x `ph` patches.
    fn fit(&mut self, pw: usize, ph: usize) {
        self.out.resize(pw * ph, 0.0);
        self.tmp.resize(pw * (ph + 3), 0.0);
    }
}

thread_local! {
    static SCRATCH: std::cell::Cell<Scratch> = std::cell::Cell::default();
}

/// `f` with this thread's [`Scratch`] ([`local::with`]).
fn with_scratch<R>(f: impl FnOnce(&mut Scratch) -> R) -> R {
    local::with(&SCRATCH, f)
}

/// `B(x + d)` for the `pw` x `ph` patch at (x0, y0), into `s.out`. The
/// whole patch shares the fractional part of `d`, so the interpolation is
/// a separable filter with one set of weights; taps outside the plane are
/// clamped to the edge.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn sample_patch(
    b: &Plane,
    x0: usize,
    y0: usize,
    pw: usize,
    ph: usize,
    d: (f32, f32),
    bicubic: bool,
    s: &mut Scratch,
) {
    let (w, h) = (b.width() as isize, b.height() as isize);
    let (fx, fy) = (d.0.floor(), d.1.floor());
    let (tx, ty) = (d.0 - fx, d.1 - fy);
    // Tap weights and the offset of the first tap.
    let (wx, wy, ntap, first) = if bicubic {
        (keys4(tx), keys4(ty), 4usize, -1isize)
    } else {
        let ([x0, x1], [y0, y1]) = (linear2(tx), linear2(ty));
        ([x0, x1, 0.0, 0.0], [y0, y1, 0.0, 0.0], 2, 0)
    };
    // Far outside, everything clamps to the edge anyway; keep the integer
    // offsets in range.
    let ix = x0 as isize + (fx.clamp(-(w as f32) - 8.0, w as f32 + 8.0) as isize) + first;
    let iy = y0 as isize + (fy.clamp(-(h as f32) - 8.0, h as f32 + 8.0) as isize) + first;
    let rows = ph + ntap - 1;
    let data = b.data();
    let inside_x = ix >= 0 && ix + (pw + ntap - 1) as isize <= w;
    for r in 0..rows {
        let yy = (iy + r as isize).clamp(0, h - 1) as usize;
        let src = &data[yy * w as usize..(yy + 1) * w as usize];
        let dst = &mut s.tmp[r * pw..(r + 1) * pw];
        if inside_x {
            let src = &src[ix as usize..ix as usize + pw + ntap - 1];
            if ntap == 4 {
                by_eights(dst, |i, o| {
                    let t = |k: usize| &src[i + k..i + k + o.len()];
                    let (t0, t1, t2, t3) = (t(0), t(1), t(2), t(3));
                    for (j, o) in o.iter_mut().enumerate() {
                        *o = wx[0] * t0[j] + wx[1] * t1[j] + wx[2] * t2[j] + wx[3] * t3[j];
                    }
                });
            } else {
                by_eights(dst, |i, o| {
                    let (t0, t1) = (&src[i..i + o.len()], &src[i + 1..i + 1 + o.len()]);
                    for (j, o) in o.iter_mut().enumerate() {
                        *o = wx[0] * t0[j] + wx[1] * t1[j];
                    }
                });
            }
        } else {
            for (i, o) in dst.iter_mut().enumerate() {
                let mut acc = 0.0;
                for (k, &wk) in wx.iter().enumerate().take(ntap) {
                    let xx = (ix + (i + k) as isize).clamp(0, w - 1) as usize;
                    acc += wk * src[xx];
                }
                *o = acc;
            }
        }
    }
    for j in 0..ph {
        let tmp = &s.tmp[j * pw..(j + ntap) * pw];
        by_eights(&mut s.out[j * pw..(j + 1) * pw], |i, o| {
            o.fill(0.0);
            for (k, &wk) in wy.iter().enumerate().take(ntap) {
                let t = &tmp[k * pw + i..k * pw + i + o.len()];
                for (ov, &tv) in o.iter_mut().zip(t) {
                    *ov += wk * tv;
                }
            }
        });
    }
}

/// `f(i, i % 8)` for each `i < len`, eight at a time: the compiler makes
/// each whole eight one vector step of the lanes `f` adds into.
#[inline(always)]
fn in_lanes(len: usize, mut f: impl FnMut(usize, usize)) {
    let whole = len / 8 * 8;
    for c in (0..whole).step_by(8) {
        for k in 0..8 {
            f(c + k, k);
        }
    }
    for i in whole..len {
        f(i, i - whole);
    }
}

/// The sum of [`in_lanes`]' eight lanes, pairwise in a fixed order.
#[inline(always)]
fn across<T: std::ops::Add<Output = T> + Copy>(l: [T; 8]) -> T {
    ((l[0] + l[1]) + (l[2] + l[3])) + ((l[4] + l[5]) + (l[6] + l[7]))
}

/// `f(i, run)` over `row` in runs of eight from `i = 0` (the last one
/// shorter), each of the eight a run of known length the compiler makes
/// one vector step of: patch rows are eight wide, and a loop of unknown
/// length left them to its scalar tail. Element by element the same
/// operations, so the same bits.
#[inline(always)]
fn by_eights(row: &mut [f32], mut f: impl FnMut(usize, &mut [f32])) {
    let whole = row.len() / 8 * 8;
    let mut chunks = row.chunks_exact_mut(8);
    for (c, o) in (&mut chunks).enumerate() {
        let o: &mut [f32; 8] = o.try_into().expect("a chunk of eight");
        f(8 * c, o);
    }
    let rest = chunks.into_remainder();
    if !rest.is_empty() {
        f(whole, rest);
    }
}

/// A template patch of A with its gradients and inverse Hessian. The
/// template and gradients are read in place, row by row (copied out, 24
/// short copies a patch were 5 to 9% of the DIS pair's time).
struct Patch<'a> {
    a: &'a Plane,
    ax: &'a Plane,
    ay: &'a Plane,
    x0: usize,
    y0: usize,
    pw: usize,
    ph: usize,
    /// Inverse of the damped Gauss-Newton Hessian `sum g g^T + lambda I`.
    hinv: [f32; 3],
}

impl<'a> Patch<'a> {
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn new(
        a: &'a Plane,
        ax: &'a Plane,
        ay: &'a Plane,
        x0: usize,
        y0: usize,
        pw: usize,
        ph: usize,
        damping: f32,
    ) -> Self {
        let n = pw * ph;
        let mut patch = Patch {
            a,
            ax,
            ay,
            x0,
            y0,
            pw,
            ph,
            hinv: [0.0; 3],
        };
        // Summed in eight lanes (column modulo eight), then across them.
        let mut h = [[0f64; 8]; 3];
        for j in 0..ph {
            let (_, gx, gy) = patch.row(j);
            in_lanes(pw, |i, k| {
                let (x, y) = (gx[i] as f64, gy[i] as f64);
                h[0][k] += x * x;
                h[1][k] += x * y;
                h[2][k] += y * y;
            });
        }
        let [mut hxx, hxy, mut hyy] = h.map(across);
        // Strictly positive damping so flat patches stay finite.
        let lambda = (damping as f64 * n as f64).max(1e-12);
        hxx += lambda;
        hyy += lambda;
        let det = hxx * hyy - hxy * hxy;
        patch.hinv = [(hyy / det) as f32, (-hxy / det) as f32, (hxx / det) as f32];
        patch
    }

    /// Row `j` of the template and of its two gradients.
    #[inline(always)]
    fn row(&self, j: usize) -> (&'a [f32], &'a [f32], &'a [f32]) {
        let (y, xs) = (self.y0 + j, self.x0..self.x0 + self.pw);
        (
            &self.a.row(y)[xs.clone()],
            &self.ax.row(y)[xs.clone()],
            &self.ay.row(y)[xs],
        )
    }

    /// Inverse-compositional search for the displacement of the patch in
    /// `b`, from `start`: Gauss-Newton steps while the patch's sum of
    /// squared differences keeps decreasing, returning the best
    /// displacement seen (`start` if the search leaves the trust region),
    /// and whether `s.out` holds `b`'s patch there (its last sample).
    #[inline(always)]
    fn search(
        &self,
        b: &Plane,
        start: (f32, f32),
        p: &Params,
        s: &mut Scratch,
    ) -> ((f32, f32), bool) {
        let (mut u, mut v) = start;
        let max = (self.pw.max(self.ph) as f32).powi(2);
        let min2 = p.min_update * p.min_update;
        let mut best = (start, f32::INFINITY);
        for it in 0..=p.iters {
            sample_patch(b, self.x0, self.y0, self.pw, self.ph, (u, v), p.bicubic, s);
            // Summed in eight lanes (column modulo eight), then across
            // them: one chain of dependent additions was a patch row's
            // latency eight times over.
            let mut l = [[0f32; 8]; 3];
            for (j, out) in s.out.chunks_exact(self.pw).enumerate() {
                let (t, gx, gy) = self.row(j);
                in_lanes(self.pw, |i, k| {
                    let r = out[i] - t[i];
                    l[0][k] += gx[i] * r;
                    l[1][k] += gy[i] * r;
                    l[2][k] += r * r;
                });
            }
            let [bx, by, ssd] = l.map(across);
            if ssd >= best.1 {
                break;
            }
            best = ((u, v), ssd);
            if it == p.iters {
                return (best.0, true);
            }
            let du = self.hinv[0] * bx + self.hinv[1] * by;
            let dv = self.hinv[1] * bx + self.hinv[2] * by;
            if du * du + dv * dv < min2 {
                return (best.0, true);
            }
            u -= du;
            v -= dv;
            if (u - start.0).powi(2) + (v - start.1).powi(2) > max
                || !(u.is_finite() && v.is_finite())
            {
                return (start, false);
            }
        }
        (best.0, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::gradient::gradient;

    /// Smooth texture: a few Gaussian blobs on a gentle ramp, shifted by
    /// (dx, dy).
    fn blobs(w: usize, h: usize, dx: f32, dy: f32) -> Plane {
        Plane::from_fn(w, h, |x, y| {
            let (x, y) = (x as f32 - dx, y as f32 - dy);
            let g = |cx: f32, cy: f32, s: f32| {
                (-((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * s * s)).exp()
            };
            0.2 + 0.004 * x + 0.5 * g(20.0, 20.0, 3.0) + 0.3 * g(26.0, 15.0, 4.0)
                - 0.2 * g(16.0, 26.0, 3.5)
        })
    }

    /// Smooth texture everywhere: a few plane waves, shifted by (dx, dy).
    fn waves(w: usize, h: usize, dx: f32, dy: f32) -> Plane {
        Plane::from_fn(w, h, |x, y| {
            let (x, y) = (x as f32 - dx, y as f32 - dy);
            0.5 + 0.2 * (0.7 * x + 0.3 * y).sin()
                + 0.15 * (0.4 * x - 0.9 * y).sin()
                + 0.1 * (0.25 * x + 0.55 * y + 1.0).cos()
        })
    }

    #[test]
    fn a_pair_is_the_two_flows() {
        let a = waves(40, 30, 0.0, 0.0);
        let b = waves(40, 30, 1.3, -0.6);
        for finest in [0, 1] {
            let p = Params {
                finest,
                ..Params::default()
            };
            let (ab, ba) = pair(&a, &b, &p);
            assert_eq!(ab, flow(&a, &b, &p, None));
            assert_eq!(ba, flow(&b, &a, &p, None));
            // One analysis of b serves both of its pairs.
            let c = waves(40, 30, 2.1, 0.4);
            let [xa, xb, xc] = [&a, &b, &c].map(|f| Analysis::new(f, &p));
            assert_eq!(pair_of(&xa, &xb, &p), (ab, ba));
            assert_eq!(pair_of(&xb, &xc, &p), pair(&b, &c, &p));
        }
    }

    #[test]
    fn buffers_kept_from_pair_to_pair_give_the_same_flows() {
        let (a, b, c) = (
            waves(40, 30, 0.0, 0.0),
            waves(40, 30, 1.3, -0.6),
            waves(40, 30, 2.1, 0.4),
        );
        let (d, e) = (waves(23, 19, 0.0, 0.0), waves(23, 19, -0.8, 0.5));
        let coarse = Params {
            finest: 1,
            ..Params::default()
        };
        let mut s = PairBuffers::default();
        // Frame after frame, then another size and other parameters (what
        // the buffers held must not matter), then the first pair again.
        let pairs = [
            (&a, &b, Params::default()),
            (&b, &c, Params::default()),
            (&d, &e, Params::default()),
            (&b, &c, coarse),
            (&a, &b, Params::default()),
        ];
        for (x, y, p) in pairs {
            let (xy, yx) = pair_with(x, y, &p, &mut s);
            assert_eq!(xy, flow(x, y, &p, None), "{}x{}", x.width(), x.height());
            assert_eq!(yx, flow(y, x, &p, None));
        }
    }

    #[test]
    fn grid_covers_the_axis() {
        let grid = |len, patch, stride| {
            let mut v = vec![99];
            let side = grid_into(len, patch, stride, &mut v);
            (v, side)
        };
        assert_eq!(grid(20, 8, 4), (vec![0, 4, 8, 12], 8));
        assert_eq!(grid(21, 8, 4), (vec![0, 4, 8, 12, 13], 8));
        assert_eq!(grid(5, 8, 4), (vec![0], 5));
    }

    #[test]
    fn single_patch_recovers_a_shift() {
        let a = blobs(48, 48, 0.0, 0.0);
        let b = blobs(48, 48, 0.6, -0.45);
        let (ax, ay) = gradient(&a);
        let p = Params {
            iters: 50,
            min_update: 1e-4,
            ..Params::default()
        };
        for bicubic in [true, false] {
            let p = Params { bicubic, ..p };
            let patch = Patch::new(&a, &ax, &ay, 16, 16, 12, 12, p.damping);
            let mut s = Scratch::new(12, 12);
            let ((u, v), sampled) = patch.search(&b, (0.0, 0.0), &p, &mut s);
            // It converged, so its last sample was at the result: the
            // patch a fresh sample there makes.
            assert!(sampled, "bicubic {bicubic}");
            let last = s.out.clone();
            sample_patch(&b, 16, 16, 12, 12, (u, v), bicubic, &mut s);
            assert_eq!(last, s.out, "bicubic {bicubic}");
            let tol = if bicubic { 0.01 } else { 0.05 };
            assert!(
                (u - 0.6).abs() < tol && (v + 0.45).abs() < tol,
                "bicubic {bicubic}: {u} {v}"
            );
        }
    }

    #[test]
    fn sampler_matches_pointwise_sampling() {
        let b = blobs(30, 30, 0.0, 0.0);
        let mut s = Scratch::new(8, 8);
        // Inside, and hanging over the top-left and bottom-right edges.
        for &(x0, y0, d) in &[
            (10, 10, (0.3f32, -0.7f32)),
            (0, 0, (-1.6, -2.2)),
            (22, 22, (2.5, 1.2)),
        ] {
            sample_patch(&b, x0, y0, 8, 8, d, true, &mut s);
            for j in 0..8 {
                for i in 0..8 {
                    let (x, y) = ((x0 + i) as f32 + d.0, (y0 + j) as f32 + d.1);
                    let inside = (1.0..28.0).contains(&x) && (1.0..28.0).contains(&y);
                    if inside {
                        let want = crate::ops::sample::sample_bicubic(&b, x, y);
                        assert!((s.out[j * 8 + i] - want).abs() < 1e-5);
                    }
                }
            }
            sample_patch(&b, x0, y0, 8, 8, d, false, &mut s);
            for j in 0..8 {
                for i in 0..8 {
                    let (x, y) = ((x0 + i) as f32 + d.0, (y0 + j) as f32 + d.1);
                    let want = sample_bilinear(&b, x, y);
                    assert!((s.out[j * 8 + i] - want).abs() < 1e-5, "{x} {y}");
                }
            }
        }
    }

    #[test]
    fn damping_keeps_a_flat_patch_at_its_guess() {
        let a = Plane::filled(32, 32, 0.5);
        let b = blobs(32, 32, 0.0, 0.0);
        let (ax, ay) = gradient(&a);
        let patch = Patch::new(&a, &ax, &ay, 8, 8, 8, 8, Params::default().damping);
        assert!(patch.hinv.iter().all(|v| v.is_finite()));
        let mut s = Scratch::new(8, 8);
        let (d, _) = patch.search(&b, (1.25, -0.5), &Params::default(), &mut s);
        assert_eq!(d, (1.25, -0.5));
    }

    #[test]
    fn search_stays_within_a_patch_side() {
        // A is a bright blob; B is the same blob far away: a patch on the
        // blob's flank is pulled past a patch side and must fall back.
        let a = blobs(64, 64, 0.0, 0.0);
        let b = blobs(64, 64, 30.0, 30.0);
        let (ax, ay) = gradient(&a);
        let p = Params::default();
        let patch = Patch::new(&a, &ax, &ay, 16, 16, 8, 8, p.damping);
        let mut s = Scratch::new(8, 8);
        let ((u, v), _) = patch.search(&b, (0.0, 0.0), &p, &mut s);
        assert!(u * u + v * v <= 64.0, "{u} {v}");
    }

    #[test]
    fn dense_flow_of_a_smooth_shift() {
        let a = waves(64, 48, 0.0, 0.0);
        let b = waves(64, 48, 0.4, -0.3);
        let p = Params {
            refine_outer: 0,
            ..Params::default()
        };
        let f = flow(&a, &b, &p, None);
        assert!(f.is_finite());
        let e = f.mean_epe(&Flow::constant(64, 48, 0.4, -0.3), 8);
        assert!(e < 0.05, "{e}");
    }

    #[test]
    fn thread_count_does_not_matter() {
        let a = waves(64, 48, 0.0, 0.0);
        let b = waves(64, 48, 0.7, 0.2);
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| flow(&a, &b, &Params::default(), None))
        };
        assert_eq!(run(1), run(3));
    }
}
