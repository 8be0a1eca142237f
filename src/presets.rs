//! Every preset and tuned constant, each with the measurement that chose it.
//!
//! The reconstruction ([`crate::reconstruct`]) takes plain [`Params`] and
//! knows no presets; this module maps a [`Preset`], the observation model
//! and the user's [`Tuning`] overrides to them. A new constant belongs here,
//! beside the figures that justify it.

use crate::flow::global::Model;
use crate::flow::{Solver, block, dis, fourier, global, hs, lk, variational};
use crate::learned::{Stage, shipped};
use crate::merge;
use crate::merge::shape::ShapeParams;
use crate::observe::Blur;
use crate::reconstruct::{ChromaMode, Fusion, Params, SampleCheck, Settings, Upscaler};

/// Quality/speed trade-off chosen on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Preset {
    Fast,
    Balanced,
    Quality,
    /// One pass, no iterative solve ([`crate::merge`]).
    Realtime,
}

impl Preset {
    /// Every preset, cheapest first.
    pub const ALL: [Preset; 4] = [
        Preset::Realtime,
        Preset::Fast,
        Preset::Balanced,
        Preset::Quality,
    ];

    /// Name as used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Fast => "fast",
            Preset::Balanced => "balanced",
            Preset::Quality => "quality",
            Preset::Realtime => "realtime",
        }
    }
}

/// Which flow solver a preset or the user picks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum FlowChoice {
    Variational,
    Dis,
    /// Block matching: `block` x `block` blocks searched over +-`range`
    /// pixels, then sub-pixel refinement ([`block`]).
    Block {
        block: usize,
        range: usize,
    },
    /// Dense pyramidal Lucas-Kanade ([`lk`]).
    Lk,
    /// Horn-Schunck, coarse to fine with warping ([`hs`]).
    Hs,
    /// Global rotation and shift from the Fourier spectra ([`fourier`]).
    Fourier,
    /// A global parametric motion fitted to DIS flow ([`global`]).
    Global(Model),
}

impl FlowChoice {
    /// One of each estimator, with default settings: the columns of
    /// `flowsr eval --sweep`.
    pub fn sweep() -> Vec<FlowChoice> {
        let d = block::Params::default();
        let mut v = vec![
            FlowChoice::Dis,
            FlowChoice::Variational,
            FlowChoice::Block {
                block: d.block,
                range: d.range,
            },
            FlowChoice::Lk,
            FlowChoice::Hs,
            FlowChoice::Fourier,
        ];
        v.extend(MODELS.map(FlowChoice::Global));
        v
    }

    /// Name as used on the command line (`--flow NAME`); it parses back.
    pub fn name(self) -> String {
        match self {
            FlowChoice::Variational => "variational".into(),
            FlowChoice::Dis => "dis".into(),
            FlowChoice::Block { block: b, range: r } => {
                let d = block::Params::default();
                if (b, r) == (d.block, d.range) {
                    "block".into()
                } else {
                    format!("block:{b}:{r}")
                }
            }
            FlowChoice::Lk => "lk".into(),
            FlowChoice::Hs => "hs".into(),
            FlowChoice::Fourier => "fourier".into(),
            FlowChoice::Global(m) => format!("global:{}", m.name()),
        }
    }
}

/// The global models, simplest first.
const MODELS: [Model; 4] = [
    Model::Translation,
    Model::Similarity,
    Model::Affine,
    Model::Homography,
];

/// Block sides and search ranges `--flow block:SIZE:RANGE` takes.
pub const BLOCK_SIZES: std::ops::RangeInclusive<usize> = 2..=64;
pub const BLOCK_RANGES: std::ops::RangeInclusive<usize> = 1..=64;

impl std::str::FromStr for FlowChoice {
    type Err = String;

    /// `dis`, `variational`, `block[:SIZE[:RANGE]]`, `lk`, `hs`,
    /// `fourier` or `global:MODEL`.
    fn from_str(s: &str) -> Result<Self, String> {
        let expected = || {
            format!(
                "flow {s:?}: expected dis, variational, block[:SIZE[:RANGE]] (SIZE {}..={}, \
                 RANGE {}..={}), lk, hs, fourier or global:MODEL (MODEL one of {})",
                BLOCK_SIZES.start(),
                BLOCK_SIZES.end(),
                BLOCK_RANGES.start(),
                BLOCK_RANGES.end(),
                MODELS.map(Model::name).join(", ")
            )
        };
        let mut parts = s.split(':');
        let choice = match (parts.next(), parts.next(), parts.next(), parts.next()) {
            (Some("dis"), None, ..) => FlowChoice::Dis,
            (Some("variational"), None, ..) => FlowChoice::Variational,
            (Some("lk"), None, ..) => FlowChoice::Lk,
            (Some("hs"), None, ..) => FlowChoice::Hs,
            (Some("fourier"), None, ..) => FlowChoice::Fourier,
            (Some("global"), Some(m), None, _) => {
                FlowChoice::Global(Model::parse(m).ok_or_else(expected)?)
            }
            (Some("block"), size, range, None) => {
                let d = block::Params::default();
                let num = |v: Option<&str>,
                           default: usize,
                           ok: &std::ops::RangeInclusive<usize>| match v {
                    None => Ok(default),
                    Some(v) => v
                        .parse::<usize>()
                        .ok()
                        .filter(|n| ok.contains(n))
                        .ok_or_else(expected),
                };
                FlowChoice::Block {
                    block: num(size, d.block, &BLOCK_SIZES)?,
                    range: num(range, d.range, &BLOCK_RANGES)?,
                }
            }
            _ => return Err(expected()),
        };
        Ok(choice)
    }
}

/// Overrides of single knobs of a preset; `None` keeps the preset's value.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tuning {
    pub flow: Option<FlowChoice>,
    /// `Some(None)` disables fusion (start from the interpolated frame).
    pub fusion: Option<Option<Fusion>>,
    pub outer: Option<usize>,
    pub cg: Option<usize>,
    pub tv: Option<f32>,
    pub robust: Option<f32>,
    pub dynamic: Option<f32>,
    pub neighbours: Option<bool>,
    pub chroma: Option<ChromaMode>,
    /// `Some(None)` turns deblurring off.
    pub deblur: Option<Option<f32>>,
    pub denoise: Option<Option<usize>>,
    /// Re-registration passes of the next frame (0 turns re-registration off).
    pub register: Option<usize>,
    pub anchor: Option<f32>,
    /// What the luma's single-frame pictures are made by (`--upscaler`).
    pub upscaler: Option<Upscaler>,
}

/// The multi-frame parameters of the preset, with the overrides applied.
///
/// All presets use DIS flow: on the shared clips (x2 `bi`, 10 frames)
/// it matched or beat the variational solver in the reconstruction
/// (vtest: 32.67 against 32.22 dB; its pedestrians are small, and the
/// variational solver's median filtering and smoothness blur their
/// motion) at a third of the time. `quality` solves longer (and above x2
/// refines each DIS level longer); `--flow variational` is one flag away.
pub fn multi_frame(scale: usize, preset: Preset, blur: Blur, t: &Tuning) -> Params {
    // CG steps an outer iteration, with the solver's Jacobi preconditioner
    // (solver.rs), which made one to three steps of each preset's plain
    // CG redundant. Tuning clips, mean Y-PSNR, plain CG -> preconditioned:
    // x2 `bi` fast 4 -> 3 steps +0.026 (plain CG at 3 lost 0.07 dB, at 2
    // 0.19), balanced 5 -> 4 +0.016 (3 steps, on a prototype: -0.015),
    // quality 8 -> 5 -0.001 (6 no better); x2 `dec` (capped 4 -> 3)
    // +0.009, +0.007, +0.006; x4 `bi` -0.004, -0.005, -0.005.
    let (mut outer, mut cg, mut refine) = match preset {
        Preset::Fast => (2, 3, 2),
        Preset::Balanced => (3, 4, 2),
        // Above x2 under a blur quality's longer solves and flow refinement
        // no longer pay (tuning clips, mean Y-PSNR; x4: 4 x 8 and 4 warps
        // 28.740, 3 x 5 and 4 warps 28.739, 3 x 5 and 2 warps, balanced's,
        // 28.768; x3: 30.387 against 30.422, and with the learned start
        // below 30.414 against 30.468), so quality solves as balanced does
        // there and keeps its motion-compensated chroma.
        Preset::Quality if scale > 2 && blur != Blur::None => (3, 4, 2),
        Preset::Quality | Preset::Realtime => (4, 5, 4),
    };
    // At x2 one refinement warp a DIS level serves every preset best (with
    // the searches' bilinear sampling, below). Mean Y-PSNR, fast / balanced
    // / quality, against 2 / 2 / 4 warps: tuning clips `bi` 0.000, +0.005,
    // +0.052, `dec` +0.005, -0.002, -0.002; evaluation clips `bi` +0.033,
    // +0.047, +0.102, `dec` +0.026, +0.021, +0.021. Instructions for 3
    // frames 640x480 -> 1280x960 (callgrind): fast 9.16 G -> 8.74 G,
    // quality 22.82 G -> 21.36 G.
    if scale == 2 {
        refine = 1;
    }
    // Less TV keeps more of the detail the neighbours bring, on real
    // footage too above x2. On the tuning clips (bikes, realshort and 30
    // frames of each sam2 train video, halved; quality, mean Y-PSNR): x4
    // 0.5: 28.395, 0.25: 28.613, 0.1: 28.740, 0.05: 28.764 (bedroom below
    // 0.1), 0: 27.720; x3 0.5: 30.007, 0.22: 30.258, 0.1: 30.387. At x4
    // 0.1 gains in fast (+0.44 dB), balanced (+0.38) and under `bd` (+0.50)
    // too, and under the realistic degradation (EVAL.md 5, at x4: fast
    // +0.08 on the tuning clips, +0.25 on the evaluation clips). At x2 the
    // exact model asks for as little (fast 0.5: 33.285, 0.25: 33.598, 0.1:
    // 33.848), but the realistic one does not: fast 31.021 at 0.5, 31.020
    // at 0.25, 30.982 at 0.1 (tuning clips; balanced and quality lose 0.08
    // at 0.1). So x2 takes 0.25: under the exact model +0.29 (fast and
    // balanced) and +0.21 dB (quality) on the evaluation clips, under the
    // realistic one fast +0.02, balanced 0.00, quality -0.05 there
    // (tuning clips 0.00, -0.02, -0.03).
    // (tv, anchor, dynamic, robust, re-registration passes of the next frame)
    let (mut tv, mut anchor, mut dynamic, mut robust, mut register) =
        (if scale > 2 { 0.1 } else { 0.25 }, 0.0, 0.05, 6.0, 0);
    let mut register_start = (outer, cg);
    if blur == Blur::None {
        // Without blur the current frame pins its own samples exactly and
        // longer solves only fit the neighbours' misregistration (dec,
        // x2: quality's 4x8 lost 0.4 dB to fast's 2x4 on the shared clips),
        // and so did longer flow refinement (4 warps: -0.15 dB).
        (outer, cg, refine) = (outer.min(2), cg.min(3), refine.min(2));
        // The LR frames alias, so their flow is biased: re-registration
        // from HR estimates measured +0.34 dB (dec x2, fast, first 30
        // frames of each shared clip, mean; +0.96 on carphone). With
        // better motion a stronger dynamic prior pays (0.05 -> 0.25), less
        // TV and a light anchor to bicubic keep static regions near
        // bicubic's level (vtest), and a wider robust scale keeps more of
        // the neighbours: these four together +0.15 dB. Passes of the
        // next frame: 3 measured +0.02 dB over 1.
        (tv, anchor, dynamic, robust) = (0.1, 0.03, 0.25, 12.0);
        register = match preset {
            Preset::Fast => 1,
            Preset::Balanced => 2,
            Preset::Quality | Preset::Realtime => 3,
        };
        // The solve before re-registration only makes the views it
        // measures and the start of the solve after it, so a short one
        // serves. Mean Y-PSNR, x2 `dec`, fast / balanced / quality, against
        // its full 2 x 3: tuning clips 1 x 1 +0.002 / +0.002 / +0.002,
        // 1 x 2 +0.001, 1 x 3 +0.002, none at all (the fused estimate)
        // -0.019 / -0.016 / -0.012 (realshort -0.12); the evaluation clips
        // 1 x 1 -0.005 each, 1 x 2 -0.002, none -0.005. Ten frames 640x480,
        // fast, medians of 3 alternated: 4.78 s -> 3.94 s (1 x 2 4.11, none
        // 3.82).
        register_start = (1, 1);
    }
    // Above x2 the luma's single-frame pictures (the fusion's base, each
    // neighbour's picture, the anchor) are `--interp learned`'s where its
    // filters are built in: on every tuning clip every preset gained
    // (mean over the six; x3 fast 30.402 -> 30.504, balanced 30.422 ->
    // 30.468, quality 30.387 -> 30.414; x4 fast 28.745 -> 28.823,
    // balanced 28.768 -> 28.805). At x2 the refinement sets were trained
    // on the Lanczos start, so it stays there.
    let upscaler = if scale > 2 && blur != Blur::None && shipped::has(scale, blur, Stage::Interp) {
        Upscaler::Learned
    } else {
        Upscaler::Interp
    };
    // The multi-frame presets' DIS searches sample B bilinearly (bicubic
    // before), as the real-time tier's do: 4.5% fewer instructions for
    // fast (3 frames 640x480, callgrind: 10.10 G -> 9.65 G). Mean Y-PSNR,
    // x2, fast / balanced / quality: the four evaluation clips `bi`
    // +0.001, +0.002, 0.000 dB, `dec` +0.028, +0.026, +0.025; the six
    // tuning clips `bi` -0.002, -0.002, -0.001, `dec` +0.015, +0.013,
    // +0.012 (bikes -0.01 to -0.02 in each). Not taken: 8 Gauss-Newton
    // steps a patch (16) and 5 SOR sweeps a refinement warp (10), each
    // within 0.02 dB on the four clips but lost on bikes (fast, `bi`:
    // -0.062 and -0.015; `dec` with bilinear sampling: -0.22 with both,
    // -0.094 with the sweeps), the three together -0.045 to -0.057 on the
    // tuning clips under `dec`.
    let dis = dis::Params {
        refine_outer: refine,
        bicubic: false,
        ..dis::Params::default()
    };
    let flow = match t.flow.unwrap_or(FlowChoice::Dis) {
        FlowChoice::Variational => Solver::Variational(variational::Params::default()),
        FlowChoice::Dis => Solver::Dis(dis),
        FlowChoice::Block { block, range } => Solver::Block(block::Params {
            block,
            range,
            ..block::Params::default()
        }),
        FlowChoice::Lk => Solver::Lk(lk::Params::default()),
        FlowChoice::Hs => Solver::Hs(hs::Params::default()),
        FlowChoice::Fourier => Solver::Fourier(fourier::Params::default()),
        FlowChoice::Global(model) => Solver::Global(global::Params {
            model,
            dense: dis,
            ..global::Params::default()
        }),
    };
    Params {
        scale,
        blur,
        flow,
        fusion: t.fusion.unwrap_or(Some(Fusion::Robust)),
        solver: Settings {
            outer: t.outer.unwrap_or(outer),
            cg: t.cg.unwrap_or(cg),
            tv: t.tv.unwrap_or(tv),
            tv_eps: 1.0,
            robust: t.robust.unwrap_or(robust),
            // The CG steps on the commuted operator (solver.rs; the
            // residuals stay exact), though it costs an exact forward pass
            // an outer iteration. Ten frames 640x480 -> 1280x960, medians
            // of three alternated runs: balanced 4.96 -> 4.41 s, quality
            // 11.66 -> 9.91 s. Mean Y-PSNR, x2 `bi`, balanced / quality:
            // evaluation clips -0.010 / -0.005, tuning clips -0.007 /
            // -0.005. Fast first gained nothing (3.75 -> 3.71 s); with the
            // exact passes' costs as they are since (decimation's picks,
            // kept buffers, 55a46be) it does: 3 frames, callgrind, 8.74 G
            // -> 8.10 G instructions, for -0.011 dB on the evaluation clips
            // and -0.010 on the tuning clips. The operator everywhere, the
            // residuals too, lost 0.08 to 0.18 dB (cube -0.31): motion
            // varies within the blur's reach. Without a blur the commuted
            // operator is the exact one, and a pass costs little less.
            commute: blur != Blur::None,
        },
        neighbours: t.neighbours.unwrap_or(true),
        dynamic: t.dynamic.unwrap_or(dynamic),
        fb_sigma: 0.5,
        // The photometric check of the flow confidence: about 15 codes at
        // 8 bit, above the aliasing a correct match leaves.
        photo_sigma: 0.06,
        // The robust fusion's similarity scale, 8 codes at 8 bit (from the
        // fusion's first version; the solver that follows sets the result).
        fusion_sigma: 8.0,
        // The views are smooth: DIS needs one refinement warp there (dec x2,
        // first 30 frames of the shared clips, fast: +0.99 dB mean over
        // bicubic with one, +0.89 with two, +0.74 with four).
        register_flow: match flow {
            Solver::Dis(d) => Solver::Dis(dis::Params {
                refine_outer: d.refine_outer.min(1),
                ..d
            }),
            other => other,
        },
        cut: 0.2,
        // Motion-compensated chroma measured better (carphone, bi x2,
        // balanced: U +0.19, V +0.65 dB over Lanczos) at about 1.5x the
        // time, so the quality preset pays for it.
        chroma: t.chroma.unwrap_or(if preset == Preset::Quality {
            ChromaMode::Motion
        } else {
            ChromaMode::Lanczos
        }),
        deblur: t.deblur.unwrap_or(None),
        denoise: t.denoise.unwrap_or(None),
        register: Some(t.register.unwrap_or(register)).filter(|&n| n > 0),
        register_start,
        anchor: t.anchor.unwrap_or(anchor),
        upscaler: t.upscaler.unwrap_or(upscaler),
        // The prior and each neighbour trusted only as far as they predict
        // the current frame's own samples (`reconstruct::SampleCheck`),
        // tuned on the tuning clips (dec x2, fast, gain over bicubic on
        // the decimation grid, mean of 7; first value with neighbours,
        // second without): no check +0.91 / +0.14 (bikes +0.50 / -0.89);
        // the prior checked at (noise, texture) (2, 0) +0.63 / +0.12,
        // (0.5, 0.5) +0.95 / +0.55, (1, 0.25) +0.93 / +0.53; with the
        // neighbours checked at (0.5, 0.5) as well +1.20 (bikes +1.98,
        // bedroom +1.67; realshort 3.65 -> 3.39); with the prior at
        // (0.5, 0.1), the neighbours at (0.5, 1) gave +1.16, at (0.5, 0.5)
        // +1.15.
        // The prior's texture share 0.2 rather than 0.5 (+1.20 / +0.56 at
        // 0.25, +1.15 / +0.44 at 0.1) keeps a prior 3 px off within 0.05
        // dB of no prior at all (`tests/never_worse.rs`). Under a blur the
        // neighbours' pictures are smooth interpolants that miss more of
        // the texture, so their check tolerates more of it (bi x2, fast,
        // over Lanczos, tuning clips: no check +0.98, texture 0.5 +1.03,
        // 1 +1.04, 2 +1.05).
        prior_check: Some(SampleCheck {
            noise: 0.5,
            texture: 0.2,
        }),
        neighbour_check: Some(SampleCheck {
            noise: 0.5,
            texture: if blur == Blur::None { 0.5 } else { 2.0 },
        }),
    }
}

/// The real-time preset's parameters, with the overrides that apply to it
/// (`neighbours`, `dynamic`).
///
/// Flow runs at DIS's half-resolution operating point (finest level 1, 8
/// Gauss-Newton steps, bilinear sampling, patches every 6 pixels, no
/// variational refinement): 0.18 dB below the full-resolution search
/// (finest level 0, 12 bicubic steps, patches every 4 pixels) on carphone
/// (`bi`, 40 frames) and 0.09 to 0.14 dB on two tuning clips, at 0.4x its
/// flow time at 640x480. Footprints of 0.7 LR pixels stretched along edges: round
/// ones lost 0.15 dB under `bi` and 0.1 to 0.4 under `dec` on carphone.
/// The rest was chosen on the tuning clips (bikes, realshort and the five
/// videos of `shared/data/train/video`, halved; first 20 frames, x2; none
/// of the four evaluation clips), mean Y-PSNR over the single-frame
/// baseline of the model's grid.
///
/// Under `bi` (the bicubic model) the LR frames hold little aliasing, so
/// the neighbours add little and the restoration most. Without
/// neighbours the Wiener filter alone gave +0.50 dB over Lanczos, with
/// them (weight floor 0.2, prior 0.5) +0.46: they cost 0.36 dB on bikes and
/// 0.31 on bedroom. A floor of 1.5 makes each sample a correction that
/// the base shares (0.2: -0.07 dB; 1 and 2: 0.00) and the dynamic
/// prior is off (0.2: 0.00; 0.5 at the old floor: -0.04 dB, and it costs
/// the merge its slowest gather), +0.62 dB with the HR residuals;
/// de-ringing then pays for a Wiener ratio of 0.02 (0.01: -0.05, 0.05:
/// -0.06 dB; without de-ringing 0.02 lost 0.09 dB to 0.05): +0.69, every
/// tuning clip above Lanczos by 0.42 dB or more. The filter keeps 4 taps
/// each side (2: -0.26 dB, 3: -0.19, 6: -0.02), and the flow its
/// operating point (finest level 2: -0.06 dB, 4 iterations: -0.04,
/// patches every 8 pixels: -0.03).
///
/// Under `dec` and `bd` (decimation: aliasing survives) the neighbours
/// carry what the base lacks: a floor of 0.2 (0.05: -0.05 dB under `dec`;
/// 1: -0.10), the Wiener ratio 0.05 (0.02: -0.12, 0.1: -0.06 dB) and no
/// de-ringing (under `bd` with it -0.19 dB at 0.05, -0.41 at 0.02). The
/// dynamic prior at 0.25, the strongest that keeps every tuning clip at
/// or above bicubic on the decimation grid under `dec` (with the own
/// samples kept, mean +0.45 dB, the least +0.008; 0.35: +0.47, least
/// +0.004; 0.5: +0.48 but dog -0.010; 1: +0.45, three clips below;
/// none: +0.28; these with the residuals read bicubically, bilinearly at
/// 0.25: +0.46, least +0.005); under `bd` 0.25 gave +0.92 dB over
/// Lanczos, 0.5 +0.90.
///
/// The base is Lanczos-3 on the centred grid (bicubic: -0.06 dB on five
/// tuning clips) and bicubic on the decimation grid.
pub fn realtime(scale: usize, blur: Blur, t: &Tuning) -> merge::Params {
    let bicubic = blur == Blur::Bicubic;
    let (floor, dynamic, restore_k) = if bicubic {
        (1.5, 0.0, 0.02)
    } else {
        (0.2, 0.25, 0.05)
    };
    merge::Params {
        scale,
        blur,
        flow: dis::Params {
            finest: 1,
            iters: 8,
            bicubic: false,
            stride: 6,
            refine_outer: 0,
            ..dis::Params::default()
        },
        shape: ShapeParams {
            radius: 0.7,
            stretch: 1.5,
            shrink: 1.0,
            strength: 0.05,
        },
        floor,
        neighbours: t.neighbours.unwrap_or(true),
        dynamic: t.dynamic.unwrap_or(dynamic),
        fb_sigma: 0.5,
        photo_sigma: 0.06,
        cut: 0.2,
        restore_radius: 4,
        restore_k,
        dering: bicubic,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn above_x2_the_luma_starts_from_the_built_in_learned_filters() {
        let t = Tuning::default();
        let up = |s, b| multi_frame(s, Preset::Balanced, b, &t).upscaler;
        assert_eq!(up(2, Blur::Bicubic), Upscaler::Interp);
        assert_eq!(up(4, Blur::Bicubic), Upscaler::Learned);
        // No set for the model: the interpolation.
        assert_eq!(up(4, Blur::None), Upscaler::Interp);
        assert_eq!(up(4, Blur::Gaussian(1.6)), Upscaler::Interp);
        assert_eq!(up(7, Blur::Bicubic), Upscaler::Interp);
        let forced = Tuning {
            upscaler: Some(Upscaler::Interp),
            ..t
        };
        let p = multi_frame(4, Preset::Balanced, Blur::Bicubic, &forced);
        assert_eq!(p.upscaler, Upscaler::Interp);
        // Above x2 quality solves as balanced does.
        let q = multi_frame(4, Preset::Quality, Blur::Bicubic, &t);
        let b = multi_frame(4, Preset::Balanced, Blur::Bicubic, &t);
        assert_eq!((q.solver, q.flow), (b.solver, b.flow));
        assert_ne!(
            multi_frame(2, Preset::Quality, Blur::Bicubic, &t).solver,
            multi_frame(2, Preset::Balanced, Blur::Bicubic, &t).solver
        );
    }

    #[test]
    fn flow_names_parse_back() {
        for f in FlowChoice::sweep() {
            assert_eq!(f.name().parse::<FlowChoice>(), Ok(f), "{}", f.name());
        }
        let custom = FlowChoice::Block {
            block: 16,
            range: 4,
        };
        assert_eq!(custom.name(), "block:16:4");
        assert_eq!("block:16:4".parse::<FlowChoice>(), Ok(custom));
        assert_eq!(
            "block:12".parse::<FlowChoice>(),
            Ok(FlowChoice::Block {
                block: 12,
                range: block::Params::default().range
            })
        );
        assert_eq!(
            "global:affine".parse::<FlowChoice>(),
            Ok(FlowChoice::Global(Model::Affine))
        );
    }

    #[test]
    fn bad_flow_names_are_refused() {
        for s in [
            "",
            "lk:3",
            "block:1",
            "block:65",
            "block:8:0",
            "block:8:7:1",
            "block:x",
            "global",
            "global:",
            "global:spline",
            "fourier:2",
            "DIS",
        ] {
            let e = s.parse::<FlowChoice>().unwrap_err();
            assert!(e.contains("expected"), "{s:?}: {e}");
        }
    }

    #[test]
    fn each_choice_names_its_solver() {
        for f in FlowChoice::sweep() {
            let t = Tuning {
                flow: Some(f),
                ..Tuning::default()
            };
            let p = multi_frame(2, Preset::Fast, Blur::Bicubic, &t);
            let ok = match (f, p.flow) {
                (FlowChoice::Dis, Solver::Dis(_))
                | (FlowChoice::Variational, Solver::Variational(_))
                | (FlowChoice::Lk, Solver::Lk(_))
                | (FlowChoice::Hs, Solver::Hs(_))
                | (FlowChoice::Fourier, Solver::Fourier(_)) => true,
                (FlowChoice::Block { block, range }, Solver::Block(b)) => {
                    (b.block, b.range) == (block, range)
                }
                (FlowChoice::Global(m), Solver::Global(g)) => g.model == m,
                _ => false,
            };
            assert!(ok, "{f:?} -> {:?}", p.flow);
        }
    }
}
