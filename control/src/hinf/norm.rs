//! An H-infinity norm computed without any Riccati equation: a logarithmic frequency sweep of the
//! largest singular value, then golden-section refinement around the largest samples. It is a
//! lower bound that converges to the norm; independent of the synthesis code, so tests can hold
//! the synthesis to it.

use super::error::HinfError;
use super::state_space::{spectral_abscissa, spectral_radius, StateSpace};
use nalgebra::Complex;

/// The estimate: the norm and the frequency where it is attained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormEstimate {
    pub norm: f64,
    pub omega_rad_s: f64,
}

fn sigma_max(ss: &StateSpace, w: f64, discrete_dt_s: Option<f64>) -> f64 {
    let s = match discrete_dt_s {
        None => Complex::new(0.0, w),
        Some(dt) => Complex::new(0.0, w * dt).exp(),
    };
    match ss.response(s) {
        Ok(g) => g.singular_values().iter().copied().fold(0.0, f64::max),
        Err(_) => f64::INFINITY,
    }
}

/// H-infinity norm of a stable system by sweep (`points` log-spaced samples from `w_lo` to `w_hi`
/// rad/s) and golden-section refinement. For a discrete system pass its sample time: the sweep
/// then runs on the unit circle up to the Nyquist frequency. Errors if the system is unstable.
pub fn hinf_norm_sweep(
    ss: &StateSpace,
    w_lo: f64,
    w_hi: f64,
    points: usize,
    discrete_dt_s: Option<f64>,
) -> Result<NormEstimate, HinfError> {
    let stable = match discrete_dt_s {
        None => spectral_abscissa(&ss.a) < 0.0,
        Some(_) => spectral_radius(&ss.a) < 1.0,
    };
    if !stable {
        return Err(HinfError::Unstable);
    }
    let w_hi = match discrete_dt_s {
        Some(dt) => w_hi.min(core::f64::consts::PI / dt),
        None => w_hi,
    };
    let points = points.max(3);
    let (l0, l1) = (w_lo.ln(), w_hi.ln());
    let ws: Vec<f64> = (0..points)
        .map(|i| (l0 + (l1 - l0) * i as f64 / (points - 1) as f64).exp())
        .collect();
    let vals: Vec<f64> = ws
        .iter()
        .map(|&w| sigma_max(ss, w, discrete_dt_s))
        .collect();
    // D (high-frequency limit) for continuous systems, and w = 0.
    let mut best = NormEstimate {
        norm: sigma_max(ss, 0.0, discrete_dt_s),
        omega_rad_s: 0.0,
    };
    if discrete_dt_s.is_none() {
        let d =
            ss.d.clone()
                .singular_values()
                .iter()
                .copied()
                .fold(0.0, f64::max);
        if d > best.norm {
            best = NormEstimate {
                norm: d,
                omega_rad_s: f64::INFINITY,
            };
        }
    }
    // Refine around the three largest local maxima.
    let mut peaks: Vec<usize> = (0..points)
        .filter(|&i| {
            (i == 0 || vals[i] >= vals[i - 1]) && (i + 1 == points || vals[i] >= vals[i + 1])
        })
        .collect();
    peaks.sort_by(|&a, &b| vals[b].total_cmp(&vals[a]));
    for &i in peaks.iter().take(3) {
        let mut a = ws[i.saturating_sub(1)].ln();
        let mut b = ws[(i + 1).min(points - 1)].ln();
        let phi = 0.618_033_988_749_895;
        let f = |lw: f64| sigma_max(ss, lw.exp(), discrete_dt_s);
        let mut c = b - phi * (b - a);
        let mut d = a + phi * (b - a);
        let (mut fc, mut fd) = (f(c), f(d));
        for _ in 0..60 {
            if fc > fd {
                b = d;
                d = c;
                fd = fc;
                c = b - phi * (b - a);
                fc = f(c);
            } else {
                a = c;
                c = d;
                fc = fd;
                d = a + phi * (b - a);
                fd = f(d);
            }
        }
        for (v, lw) in [(vals[i], ws[i].ln()), (fc, c), (fd, d)] {
            if v > best.norm {
                best = NormEstimate {
                    norm: v,
                    omega_rad_s: lw.exp(),
                };
            }
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    #[test]
    fn first_and_second_order_peaks() {
        let g1 = StateSpace::new(
            DMatrix::from_element(1, 1, -1.0),
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::zeros(1, 1),
        )
        .unwrap();
        let n = hinf_norm_sweep(&g1, 1e-3, 1e3, 200, None).unwrap();
        assert!((n.norm - 1.0).abs() < 1e-5, "{}", n.norm);
        // 1 / (s^2 + 2 z s + 1), z = 0.1: peak 1 / (2 z sqrt(1 - z^2)).
        let z = 0.1;
        let g2 = StateSpace::new(
            DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, -2.0 * z]),
            DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
            DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            DMatrix::zeros(1, 1),
        )
        .unwrap();
        let n = hinf_norm_sweep(&g2, 1e-2, 1e2, 100, None).unwrap();
        let want = 1.0 / (2.0 * z * (1.0 - z * z).sqrt());
        assert!((n.norm - want).abs() < 1e-6 * want, "{} vs {want}", n.norm);
        assert!((n.omega_rad_s - (1.0 - 2.0 * z * z).sqrt()).abs() < 1e-3);
    }

    #[test]
    fn unstable_system_has_no_finite_norm() {
        let g = StateSpace::new(
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::zeros(1, 1),
        )
        .unwrap();
        assert!(hinf_norm_sweep(&g, 1e-3, 1e3, 100, None).is_err());
    }
}
