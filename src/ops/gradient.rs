//! Finite-difference derivatives of a plane.

use rayon::prelude::*;

use crate::frame::Plane;

/// Horizontal and vertical derivatives with the 5-point stencil
/// `[1, -8, 0, 8, -1] / 12`, edges clamped.
pub fn gradient(p: &Plane) -> (Plane, Plane) {
    let (mut dx, mut dy) = (Plane::new(0, 0), Plane::new(0, 0));
    gradient_into(p, &mut dx, &mut dy);
    (dx, dy)
}

/// [`gradient`] into `dx` and `dy`: planes kept from frame to frame.
pub fn gradient_into(p: &Plane, dx: &mut Plane, dy: &mut Plane) {
    let (w, h) = (p.width(), p.height());
    dx.reshape(w, h);
    if w > 0 && h > 0 {
        dx.data_mut()
            .par_chunks_mut(w)
            .enumerate()
            .for_each(|(y, o)| dx_row(p, y, o));
    }
    dy_into(p, dy);
}

/// [`gradient`]'s vertical derivative alone, into `dy`: for a second
/// derivative `d/dy` of a first one, where `d/dx` would be thrown away.
pub fn dy_into(p: &Plane, dy: &mut Plane) {
    let (w, h) = (p.width(), p.height());
    dy.reshape(w, h);
    if w == 0 || h == 0 {
        return;
    }
    dy.data_mut()
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(y, o)| dy_row(p, y, o));
}

const K: f32 = 1.0 / 12.0;

/// Row `y` of [`gradient`]'s horizontal derivative into `o` (the
/// plane's width).
pub fn dx_row(p: &Plane, y: usize, o: &mut [f32]) {
    let w = p.width();
    let r = p.row(y);
    // The interior as shifted slices (it vectorises), then the borders
    // with their clamps.
    if w > 4 {
        let taps = r.iter().zip(&r[1..]).zip(&r[3..]).zip(&r[4..]);
        for (v, (((&a, &b), &c), &e)) in o[2..w - 2].iter_mut().zip(taps) {
            *v = (a - 8.0 * b + 8.0 * c - e) * K;
        }
    }
    let at = |x: isize| r[x.clamp(0, w as isize - 1) as usize];
    for x in (0..w).filter(|&x| x < 2 || x + 2 >= w) {
        let xi = x as isize;
        o[x] = (at(xi - 2) - 8.0 * at(xi - 1) + 8.0 * at(xi + 1) - at(xi + 2)) * K;
    }
}

/// Row `y` of [`gradient`]'s vertical derivative into `o` (the plane's
/// width).
pub fn dy_row(p: &Plane, y: usize, o: &mut [f32]) {
    let h = p.height();
    let row = |d: isize| p.row((y as isize + d).clamp(0, h as isize - 1) as usize);
    let (a, b, c, e) = (row(-2), row(-1), row(1), row(2));
    for (x, v) in o.iter_mut().enumerate() {
        *v = (a[x] - 8.0 * b[x] + 8.0 * c[x] - e[x]) * K;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dy_into_is_the_gradients_vertical_half() {
        let p = Plane::from_fn(9, 6, |x, y| ((x * 13 + y * 29) % 7) as f32 * 0.3);
        let mut dy = Plane::filled(3, 3, 5.0);
        dy_into(&p, &mut dy);
        assert_eq!(dy, gradient(&p).1);
    }

    #[test]
    fn gradient_matches_the_clamped_stencil() {
        let p = Plane::from_fn(7, 5, |x, y| ((x * 31 + y * 17) % 11) as f32);
        let (dx, dy) = gradient(&p);
        let at = |x: isize, y: isize| p.get_clamped(x, y);
        for y in 0..5isize {
            for x in 0..7isize {
                let wx =
                    (at(x - 2, y) - 8.0 * at(x - 1, y) + 8.0 * at(x + 1, y) - at(x + 2, y)) / 12.0;
                let wy =
                    (at(x, y - 2) - 8.0 * at(x, y - 1) + 8.0 * at(x, y + 1) - at(x, y + 2)) / 12.0;
                assert!((dx.get(x as usize, y as usize) - wx).abs() < 1e-5);
                assert!((dy.get(x as usize, y as usize) - wy).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn gradient_of_a_ramp() {
        let p = Plane::from_fn(10, 10, |x, y| 0.5 * x as f32 + 0.25 * y as f32);
        let (dx, dy) = gradient(&p);
        assert!((dx.get(5, 5) - 0.5).abs() < 1e-6);
        assert!((dy.get(5, 5) - 0.25).abs() < 1e-6);
    }
}
