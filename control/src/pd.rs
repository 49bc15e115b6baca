//! A PD law with a filtered derivative and a feed-forward term, for the conveyor table axis of the
//! foundation (the H-infinity controller replaces it where configured).
//!
//! u = kp e + kd d/dt(e) filtered by 1/(tf s + 1), discretised by backward Euler at the task's
//! period, plus a feed-forward computed by the caller. Allocation-free; the state is two numbers.

/// Gains and filter of the law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdGains {
    pub kp: f64,
    pub kd: f64,
    /// Time constant of the derivative's low-pass, s (0 = unfiltered difference).
    pub filter_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pd {
    gains: PdGains,
    dt_s: f64,
    prev_e: Option<f64>,
    de_filtered: f64,
}

impl Pd {
    pub fn new(gains: PdGains, dt_s: f64) -> Self {
        Self {
            gains,
            dt_s,
            prev_e: None,
            de_filtered: 0.0,
        }
    }

    /// Forgets the error history (on a mode change, so the derivative does not kick).
    pub fn reset(&mut self) {
        self.prev_e = None;
        self.de_filtered = 0.0;
    }

    pub fn set_gains(&mut self, gains: PdGains) {
        self.gains = gains;
    }

    /// The filtered derivative of the error, units of e per second.
    pub fn derivative(&self) -> f64 {
        self.de_filtered
    }

    /// One step: error `e`, feed-forward `ff`; returns the unclipped output.
    pub fn step(&mut self, e: f64, ff: f64) -> f64 {
        let raw = match self.prev_e {
            Some(p) => (e - p) / self.dt_s,
            None => 0.0,
        };
        self.prev_e = Some(e);
        // Backward Euler of tf x' + x = raw.
        let a = self.gains.filter_s / (self.gains.filter_s + self.dt_s);
        self.de_filtered = a * self.de_filtered + (1.0 - a) * raw;
        self.gains.kp * e + self.gains.kd * self.de_filtered + ff
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rtcd_sim::conveyor::{ConveyorCell, ConveyorParams};

    #[test]
    fn proportional_and_derivative_parts() {
        let mut pd = Pd::new(
            PdGains {
                kp: 2.0,
                kd: 0.5,
                filter_s: 0.0,
            },
            0.01,
        );
        assert_eq!(pd.step(1.0, 0.0), 2.0);
        // Ramp of 0.1 per step = 10 per second: kd * 10 = 5.
        assert!((pd.step(1.1, 0.25) - (2.2 + 5.0 + 0.25)).abs() < 1e-12);
        pd.reset();
        assert_eq!(pd.step(3.0, 0.0), 6.0);
    }

    #[test]
    fn the_filter_converges_to_the_true_slope() {
        let mut pd = Pd::new(
            PdGains {
                kp: 0.0,
                kd: 1.0,
                filter_s: 0.005,
            },
            0.001,
        );
        let mut u = 0.0;
        for i in 0..200 {
            u = pd.step(0.002 * i as f64, 0.0);
        }
        assert!((u - 2.0).abs() < 1e-6, "{u}");
    }

    #[test]
    fn pd_with_feedforward_tracks_a_ramp_on_the_servo() {
        // The closed loop of the foundation: table K/(s(tau s+1)) following a belt at 0.2 m/s.
        let p = ConveyorParams {
            belt_ripple_rel: 0.0,
            sensor_noise_m: 0.0,
            ..Default::default()
        };
        let (k, v) = (p.gain_m_per_v_s, 0.2);
        let mut cell = ConveyorCell::new(p).unwrap();
        let mut pd = Pd::new(
            PdGains {
                kp: 450.0,
                kd: 17.0,
                filter_s: 0.003,
            },
            1e-3,
        );
        let mut x_t = 0.0;
        let mut last_err: f64 = 0.0;
        for i in 0..2000 {
            let t = i as f64 * 1e-3;
            let e = v * t - x_t;
            let u = pd.step(e, v / k).clamp(-10.0, 10.0);
            cell.step(u, 1e-3);
            x_t = cell.truth().table_x_m;
            last_err = e;
        }
        assert!(last_err.abs() < 1e-5, "steady error {last_err}");
    }
}
