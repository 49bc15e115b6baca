//! The booms' assumed bending modes: clamped-free beam shapes and their eigenvalues.

pub(super) const BETA_L: [f64; 2] = [1.875_104_068_711_961, 4.694_091_132_974_175];

/// Clamped-free bending mode `j` (0 or 1) of a beam of length `l`: value and slope at `x`.
pub(super) fn bending_mode(j: usize, l: f64, x: f64) -> (f64, f64) {
    let b = BETA_L[j] / l;
    let bl = BETA_L[j];
    let s = (bl.cosh() + bl.cos()) / (bl.sinh() + bl.sin());
    let bx = b * x;
    let phi = bx.cosh() - bx.cos() - s * (bx.sinh() - bx.sin());
    let dphi = b * (bx.sinh() + bx.sin() - s * (bx.cosh() - bx.cos()));
    (phi, dphi)
}
