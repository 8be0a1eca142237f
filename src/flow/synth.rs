//! Views of a real scene through a moving camera, with their exact flow:
//! the known answers the flow solvers are tested and tuned against.

use super::Flow;
use crate::frame::Plane;
use crate::ops::kernel::keys;

/// A camera of `s` times lower resolution looking at `hr`, LR pixel `o`
/// seeing the scene at `(o + 0.5) s - 0.5 - s * d(o)` (bicubic
/// antialiasing, as the `bi` protocol): the flow from the undisplaced view
/// to this one is `w` with `w(x) = d(x + w(x))`.
pub fn view(hr: &Plane, s: usize, d: &dyn Fn(f64, f64) -> (f64, f64)) -> Plane {
    let sf = s as f64;
    let (w, h) = (hr.width() / s, hr.height() / s);
    Plane::from_fn(w, h, |ox, oy| {
        let (dx, dy) = d(ox as f64, oy as f64);
        let cx = (ox as f64 + 0.5) * sf - 0.5 - sf * dx;
        let cy = (oy as f64 + 0.5) * sf - 0.5 - sf * dy;
        let r = 2 * s as i64 + 1;
        let (mut acc, mut norm) = (0.0, 0.0);
        for j in cy.floor() as i64 - r..=cy.floor() as i64 + r {
            let wy = keys((cy - j as f64) / sf, -0.5);
            for i in cx.floor() as i64 - r..=cx.floor() as i64 + r {
                let wgt = wy * keys((cx - i as f64) / sf, -0.5);
                acc += wgt * hr.get_clamped(i as isize, j as isize) as f64;
                norm += wgt;
            }
        }
        (acc / norm) as f32
    })
}

/// The true flow for displacement `d`: solves `w = d(x + w)`.
pub fn truth(w: usize, h: usize, d: &dyn Fn(f64, f64) -> (f64, f64)) -> Flow {
    let mut f = Flow::zero(w, h);
    for y in 0..h {
        for x in 0..w {
            let (mut u, mut v) = (0.0, 0.0);
            for _ in 0..20 {
                (u, v) = d(x as f64 + u, y as f64 + v);
            }
            f.u.set(x, y, u as f32);
            f.v.set(x, y, v as f32);
        }
    }
    f
}
