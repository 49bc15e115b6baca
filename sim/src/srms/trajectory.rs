//! The manoeuvre's joint path: the trajectory (37) of the paper.

/// Joint angles of the trajectory (37) at `t` (rad), with rates (rad/s): from `theta0` to
/// `theta_t` over `t_final_s`, held at the ends.
pub fn trajectory37(theta0: f64, theta_t: f64, t_final_s: f64, t: f64) -> (f64, f64, f64) {
    let tau = (t / t_final_s).clamp(0.0, 1.0);
    let w = 2.0 * std::f64::consts::PI;
    let inside = t > 0.0 && t < t_final_s;
    let (sin_wt, cos_wt) = (w * tau).sin_cos();
    let th = (theta_t - theta0) * (tau - sin_wt / w) + theta0;
    let thd = if inside {
        (theta_t - theta0) / t_final_s * (1.0 - cos_wt)
    } else {
        0.0
    };
    let thdd = if inside {
        (theta_t - theta0) / (t_final_s * t_final_s) * w * sin_wt
    } else {
        0.0
    };
    (th, thd, thdd)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trajectory_endpoints() {
        let (a, ad, _) = trajectory37(0.0, 0.4, 20.0, 0.0);
        let (b, bd, _) = trajectory37(0.0, 0.4, 20.0, 20.0);
        let (c, cd, _) = trajectory37(0.0, 0.4, 20.0, 10.0);
        assert!(a.abs() < 1e-15 && ad.abs() < 1e-15 && (b - 0.4).abs() < 1e-15 && bd == 0.0);
        assert!((c - 0.2).abs() < 1e-12 && (cd - 0.04).abs() < 1e-12);
    }
}
