//! NEDI on the committed sample clip: plane sizes of real 4:2:0 frames,
//! and (ignored, `--ignored --nocapture`) the Y-PSNR and speed figures
//! against bicubic under `dec` (decimation, Dec grid) and `bi` (bicubic
//! downscale, centred grid).

mod common;

use std::time::Instant;

use flowsr::eval::degrade;
use flowsr::interp::{Grid, Method, nedi, separable};
use flowsr::metrics::psnr;
use flowsr::observe::Blur;
use flowsr::{Frame, Plane};

fn frames() -> Vec<Frame> {
    (0..30)
        .map(|k| common::sample_frame(k, k as u64, |_, x| x))
        .collect()
}

#[test]
fn real_frames_keep_their_plane_sizes() {
    let f = common::sample_frame(3, 3, |_, x| x);
    // An odd-sized crop (75x51): its chroma (38x26) is one off half the
    // luma each way, so its outputs are one off the scaled chroma size.
    let lr = f;
    let crop = |p: &Plane, w: usize, h: usize| Plane::from_fn(w, h, |x, y| p.get(x, y));
    let planes = [crop(&lr.planes[0], 75, 51), crop(&lr.planes[1], 38, 26)];
    for s in [2, 4, 8] {
        let sizes = lr.format.plane_sizes(75 * s, 51 * s);
        for (p, &(w, h)) in planes.iter().zip(&sizes) {
            for grid in [Grid::Dec, Grid::Centred] {
                let o = nedi::upscale(p, s, w, h, grid, Some(255.0));
                assert_eq!((o.width(), o.height()), (w, h));
                assert!(o.data().iter().all(|v| (0.0..=255.0).contains(v)));
            }
        }
    }
}

fn ms(f: impl FnMut()) -> f64 {
    let mut f = f;
    f();
    let n = 20;
    let t = Instant::now();
    for _ in 0..n {
        f();
    }
    t.elapsed().as_secs_f64() * 1e3 / n as f64
}

#[test]
#[ignore = "figures: run with --ignored --nocapture (best in an optimised build)"]
fn figures() {
    let hr = frames();
    for s in [2, 4] {
        for (name, blur, grid) in [
            ("dec", Blur::None, Grid::Dec),
            ("bi", Blur::Bicubic, Grid::Centred),
        ] {
            let (mut pn, mut pb) = (0.0, 0.0);
            for f in &hr {
                let lr = degrade(f, s, blur);
                let (y, ly) = (&f.planes[0], &lr.planes[0]);
                let (w, h) = (y.width(), y.height());
                let ne = nedi::upscale(ly, s, w, h, grid, Some(255.0));
                let bc = separable::resize_clamped(
                    ly,
                    s as f64,
                    w,
                    h,
                    Method::Bicubic,
                    grid,
                    Some(255.0),
                );
                pn += psnr(y, &ne, 255.0, 8);
                pb += psnr(y, &bc, 255.0, 8);
            }
            let n = hr.len() as f64;
            println!(
                "x{s} {name}: Y-PSNR NEDI {:.3} dB, bicubic {:.3} dB",
                pn / n,
                pb / n
            );
        }
    }
    let ly = &hr[0].planes[0];
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let tn = ms(|| {
                nedi::upscale(ly, 2, 352, 288, Grid::Dec, Some(255.0));
            });
            let tc = ms(|| {
                nedi::upscale(ly, 2, 352, 288, Grid::Centred, Some(255.0));
            });
            let tb = ms(|| {
                separable::resize_clamped(
                    ly,
                    2.0,
                    352,
                    288,
                    Method::Bicubic,
                    Grid::Centred,
                    Some(255.0),
                );
            });
            println!(
                "{threads} thread(s), 176x144 -> 352x288 luma: NEDI Dec {tn:.2} ms, NEDI Centred {tc:.2} ms, bicubic {tb:.3} ms"
            );
        });
    }
}
