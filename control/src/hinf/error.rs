//! The error of the H-infinity synthesis, its state-space algebra, Riccati solvers, norms and
//! discretisation.

use std::fmt;

use nalgebra::Complex;

/// Which of the two Riccati equations of the synthesis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Riccati {
    X,
    Y,
}

impl fmt::Display for Riccati {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Riccati::X => "X",
            Riccati::Y => "Y",
        })
    }
}

/// What the synthesis or its algebra refused, in kind; `Display` gives the one-line text.
#[derive(Debug, Clone, PartialEq)]
pub enum HinfError {
    /// A named parameter outside its domain: `"{name} must be {requirement}, got {value}"`.
    InvalidParameter {
        name: &'static str,
        value: f64,
        requirement: &'static str,
    },
    /// The conveyor table's first-order plant needs a positive gain and time constant.
    PlantParameters {
        gain_m_per_v_s: f64,
        tau_s: f64,
        shift_rad_s: f64,
    },
    /// The design's sample rate or gamma margin.
    DesignParameters { rate_hz: f64, gamma_margin: f64 },
    /// The discrete controller's output limit or sample time.
    ControllerLimits { u_limit_v: f64, dt_s: f64 },
    /// A weight whose transfer function is not proper or has a zero denominator.
    WeightImproper,
    /// A weight with a pole in the closed right half plane.
    WeightPoleUnstable { pole: f64 },
    /// A weight of the mixed-sensitivity problem (`factor` numbers the extra factors of W1).
    Weight {
        weight: &'static str,
        factor: Option<usize>,
        source: Box<HinfError>,
    },
    /// A non-square A matrix.
    ANotSquare { rows: usize, cols: usize },
    /// B and C that do not fit the order of A.
    BcShape {
        n: usize,
        b_rows: usize,
        b_cols: usize,
        c_rows: usize,
        c_cols: usize,
    },
    /// A D matrix that does not fit B and C.
    DShape {
        rows: usize,
        cols: usize,
        got_rows: usize,
        got_cols: usize,
    },
    /// A state-space matrix with a NaN or infinite entry.
    NonFiniteMatrix,
    /// The frequency response at a pole.
    ResponseSingular { s: Complex<f64> },
    /// A series connection whose outputs do not match the next system's inputs.
    SeriesShape { outputs: usize, inputs: usize },
    /// A generalized plant whose size is not the sum of its partition.
    PlantShape {
        inputs: usize,
        outputs: usize,
        nw_nu: usize,
        nz_ny: usize,
    },
    /// A partition the synthesis cannot handle.
    PlantPartition {
        nw: usize,
        nu: usize,
        nz: usize,
        ny: usize,
    },
    /// A plant in which y feeds through from u.
    D22NotZero,
    /// A controller whose size does not fit the plant's u and y (out x in).
    ControllerShape {
        outputs: usize,
        inputs: usize,
        nu: usize,
        ny: usize,
    },
    /// A discrete controller with more than one input or output.
    ControllerNotSiso { inputs: usize, outputs: usize },
    /// A discrete controller above the order its fixed storage holds.
    ControllerOrder { n: usize, max: usize },
    /// The Tustin map at a pole of s = 2/T.
    TustinSingular,
    /// The doubling iteration of the anti-windup gain met a singular step.
    AntiWindupSingular,
    /// No anti-windup gain makes the observer stable.
    NotDetectable,
    /// The H-infinity norm of an unstable system.
    Unstable,
    /// A Lyapunov equation without a unique solution.
    LyapunovSingular,
    /// A matrix sign iterate with an eigenvalue at 0.
    SignSingular,
    /// The matrix sign iteration ran away.
    SignDiverged,
    /// The matrix sign iteration stalled at residual `residual`.
    SignNotConverged { residual: f64 },
    /// A Riccati equation whose matrices are not all n x n.
    CareShape { n: usize },
    /// A Riccati equation without a stabilising solution.
    CareNoStabilising,
    /// A Riccati solution with a NaN or infinite entry.
    CareNonFinite,
    /// A named matrix of the synthesis without an inverse.
    Singular { what: &'static str },
    /// A named matrix of the synthesis without a Cholesky factor.
    NotPositiveDefinite { what: &'static str },
    /// D12 without full column rank.
    D12Rank,
    /// D21 without full row rank.
    D21Rank,
    /// A gamma that D11 alone already rules out.
    GammaBelowBound { gamma: f64, bound: f64 },
    /// One Riccati equation of the test at `gamma` has no solution.
    RiccatiFailed {
        which: Riccati,
        gamma: f64,
        source: Box<HinfError>,
    },
    /// A Riccati solution that does not stabilise.
    NotStabilising { which: Riccati, gamma: f64 },
    /// A Riccati solution that is not positive semi-definite.
    NotPsd {
        which: Riccati,
        gamma: f64,
        min_eig: f64,
        norm: f64,
    },
    /// The coupling condition rho(XY) < gamma^2.
    Coupling { rho: f64, gamma_sq: f64 },
    /// The gamma iteration found no upper end of the bracket.
    NoGamma,
    /// A controller mode above the reduction's threshold that is complex or unstable.
    FastModeNotResidualisable { pole: Complex<f64> },
}

impl fmt::Display for HinfError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use HinfError as E;
        match self {
            E::InvalidParameter {
                name,
                value,
                requirement,
            } => write!(f, "{name} must be {requirement}, got {value}"),
            E::PlantParameters {
                gain_m_per_v_s,
                tau_s,
                shift_rad_s,
            } => write!(
                f,
                "plant needs K > 0, tau > 0, shift >= 0; got {gain_m_per_v_s}, {tau_s}, {shift_rad_s}"
            ),
            E::DesignParameters {
                rate_hz,
                gamma_margin,
            } => write!(
                f,
                "rate_hz must be > 0 and gamma_margin >= 1, got {rate_hz}, {gamma_margin}"
            ),
            E::ControllerLimits { u_limit_v, dt_s } => write!(
                f,
                "u_limit_v and dt_s must be positive, got {u_limit_v}, {dt_s}"
            ),
            E::WeightImproper => f.write_str("weight is improper or has a zero denominator"),
            E::WeightPoleUnstable { pole } => {
                write!(f, "weight pole at s = {pole} must be stable")
            }
            E::Weight {
                weight,
                factor: None,
                source,
            } => write!(f, "{weight}: {source}"),
            E::Weight {
                weight,
                factor: Some(i),
                source,
            } => write!(f, "{weight} factor {i}: {source}"),
            E::ANotSquare { rows, cols } => write!(f, "A must be square, got {rows}x{cols}"),
            E::BcShape {
                n,
                b_rows,
                b_cols,
                c_rows,
                c_cols,
            } => write!(
                f,
                "B must have {n} rows and C {n} columns, got B {b_rows}x{b_cols}, C {c_rows}x{c_cols}"
            ),
            E::DShape {
                rows,
                cols,
                got_rows,
                got_cols,
            } => write!(f, "D must be {rows}x{cols}, got {got_rows}x{got_cols}"),
            E::NonFiniteMatrix => f.write_str("state-space matrices contain a non-finite entry"),
            E::ResponseSingular { s } => write!(f, "sI - A is singular at s = {s}"),
            E::SeriesShape { outputs, inputs } => write!(
                f,
                "series connection: {outputs} outputs feed {inputs} inputs"
            ),
            E::PlantShape {
                inputs,
                outputs,
                nw_nu,
                nz_ny,
            } => write!(
                f,
                "generalized plant has {inputs} inputs and {outputs} outputs, not nw+nu = {nw_nu} and nz+ny = {nz_ny}"
            ),
            E::PlantPartition { nw, nu, nz, ny } => write!(
                f,
                "need nu, ny >= 1, nw >= ny, nz >= nu; got nw {nw}, nu {nu}, nz {nz}, ny {ny}"
            ),
            E::D22NotZero => f.write_str("D22 must be zero (y must not feed through from u)"),
            E::ControllerShape {
                outputs,
                inputs,
                nu,
                ny,
            } => write!(
                f,
                "controller is {outputs}x{inputs} (out x in), the plant needs {nu}x{ny}"
            ),
            E::ControllerNotSiso { inputs, outputs } => write!(
                f,
                "controller must be SISO, got {inputs} in, {outputs} out"
            ),
            E::ControllerOrder { n, max } => {
                write!(f, "controller order {n} above MAX_ORDER {max}")
            }
            E::TustinSingular => f.write_str("Tustin: I - A T/2 is singular (a pole at s = 2/T)"),
            E::AntiWindupSingular => f.write_str("anti-windup gain: doubling step singular"),
            E::NotDetectable => f.write_str("anti-windup gain: (A, C) not detectable"),
            E::Unstable => f.write_str("system is unstable: its H-infinity norm is infinite"),
            E::LyapunovSingular => f.write_str(
                "Lyapunov equation is singular (A has eigenvalues summing to zero)",
            ),
            E::SignSingular => f.write_str("matrix sign: singular iterate (eigenvalue at 0)"),
            E::SignDiverged => f.write_str("matrix sign: iteration diverged"),
            E::SignNotConverged { residual } => write!(
                f,
                "matrix sign did not converge (||Z^2 - I|| = {residual:.1e}): Hamiltonian eigenvalues on the imaginary axis"
            ),
            E::CareShape { n } => write!(f, "care: A, R, Q must be {n}x{n}"),
            E::CareNoStabilising => {
                f.write_str("care: stable subspace is not a graph (no stabilising solution)")
            }
            E::CareNonFinite => f.write_str("care: non-finite solution"),
            E::Singular { what } => write!(f, "{what} is singular"),
            E::NotPositiveDefinite { what } => write!(f, "{what} is not positive definite"),
            E::D12Rank => f.write_str("D12 must have full column rank"),
            E::D21Rank => f.write_str("D21 must have full row rank"),
            E::GammaBelowBound { gamma, bound } => {
                write!(f, "gamma {gamma} is not above the D11 bound {bound}")
            }
            E::RiccatiFailed {
                which,
                gamma,
                source,
            } => write!(f, "{which} Riccati at gamma {gamma}: {source}"),
            E::NotStabilising { which, gamma } => {
                write!(f, "{which} at gamma {gamma} is not stabilising")
            }
            E::NotPsd {
                which,
                gamma,
                min_eig,
                norm,
            } => write!(
                f,
                "{which} at gamma {gamma} is not PSD (min eig {min_eig:.3e}, norm {norm:.3e})"
            ),
            E::Coupling { rho, gamma_sq } => write!(
                f,
                "rho(XY) = {rho:.6} is not below gamma^2 = {gamma_sq:.6}"
            ),
            E::NoGamma => f.write_str("no gamma below 1e8 passes the two-Riccati test"),
            E::FastModeNotResidualisable { pole } => write!(
                f,
                "controller pole {pole} above the reduction's threshold is complex or unstable"
            ),
        }
    }
}

impl std::error::Error for HinfError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            HinfError::Weight { source, .. } | HinfError::RiccatiFailed { source, .. } => {
                Some(source.as_ref())
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error;

    #[test]
    fn wrapped_errors_keep_their_text_and_source() {
        let e = HinfError::RiccatiFailed {
            which: Riccati::Y,
            gamma: 2.5,
            source: Box::new(HinfError::CareNonFinite),
        };
        assert_eq!(
            e.to_string(),
            "Y Riccati at gamma 2.5: care: non-finite solution"
        );
        assert_eq!(e.source().unwrap().to_string(), "care: non-finite solution");
        let w = HinfError::Weight {
            weight: "W1",
            factor: Some(2),
            source: Box::new(HinfError::WeightPoleUnstable { pole: 3.0 }),
        };
        assert_eq!(
            w.to_string(),
            "W1 factor 2: weight pole at s = 3 must be stable"
        );
    }

    #[test]
    fn numbers_are_formatted_as_before() {
        let e = HinfError::NotPsd {
            which: Riccati::X,
            gamma: 1.5,
            min_eig: -0.00123,
            norm: 42.0,
        };
        assert_eq!(
            e.to_string(),
            "X at gamma 1.5 is not PSD (min eig -1.230e-3, norm 4.200e1)"
        );
        let c = HinfError::Coupling {
            rho: 1.0,
            gamma_sq: 0.5,
        };
        assert_eq!(
            c.to_string(),
            "rho(XY) = 1.000000 is not below gamma^2 = 0.500000"
        );
    }
}
