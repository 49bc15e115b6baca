//! The error of the models' constructors and steps.

use std::fmt;

use crate::sonar::Reflector;

/// What a model refused, in kind; `Display` gives the one-line text.
#[derive(Debug, Clone, PartialEq)]
pub enum SimError {
    /// A named parameter outside its domain: `"{name} must be {requirement}, got {value}"`.
    InvalidParameter {
        name: &'static str,
        value: f64,
        requirement: &'static str,
    },
    /// A named setting breaking a rule whose text carries no value: `"{name} must be {requirement}"`.
    InvalidSetting {
        name: &'static str,
        requirement: &'static str,
    },
    /// A noise standard deviation the normal distribution rejects.
    NoiseDistribution {
        name: &'static str,
        source: rand_distr::NormalError,
    },
    /// An SRMS link (numbered from 1) with inconsistent mass properties.
    InvalidLink { link: usize, reason: &'static str },
    /// An SRMS boom (numbered as its link) with a non-positive stiffness.
    InvalidBoom { boom: usize, reason: &'static str },
    /// The SRMS payload's mass properties.
    InvalidPayload { reason: &'static str },
    /// An integration step that is not finite and positive.
    InvalidStep { h_s: f64 },
    /// The mass matrix has no Cholesky factor.
    MassMatrixNotPositiveDefinite,
    /// The Newton matrix of the implicit midpoint step is singular.
    SingularNewtonMatrix,
    /// The Newton matrix was needed before it was factored.
    MissingNewtonMatrix,
    /// Newton's iteration of the implicit midpoint step did not converge.
    NewtonNotConverged,
    /// The sonar array's geometry; the text says which rule it breaks.
    SonarGeometry(String),
    /// The sonar transmit pulse; the text says which rule it breaks.
    SonarExcitation(String),
    /// The sonar configuration; the text says which rule it breaks.
    SonarConfig(String),
    /// A render buffer whose length is not one frame.
    FrameSize { got: usize, expected: usize },
    /// A reflector outside the rendered range or field of view.
    ReflectorOutOfRange(Reflector),
}

impl fmt::Display for SimError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SimError::InvalidParameter {
                name,
                value,
                requirement,
            } => write!(f, "{name} must be {requirement}, got {value}"),
            SimError::InvalidSetting { name, requirement } => {
                write!(f, "{name} must be {requirement}")
            }
            SimError::NoiseDistribution { name, source } => write!(f, "{name}: {source}"),
            SimError::InvalidLink { link, reason } => write!(f, "link {link}: {reason}"),
            SimError::InvalidBoom { boom, reason } => write!(f, "boom {boom}: {reason}"),
            SimError::InvalidPayload { reason } => write!(f, "payload: {reason}"),
            SimError::InvalidStep { h_s } => write!(f, "step must be > 0, got {h_s}"),
            SimError::MassMatrixNotPositiveDefinite => {
                f.write_str("mass matrix not positive definite")
            }
            SimError::SingularNewtonMatrix => f.write_str("singular Newton matrix"),
            SimError::MissingNewtonMatrix => f.write_str("no Newton matrix"),
            SimError::NewtonNotConverged => {
                f.write_str("implicit midpoint: Newton iteration did not converge")
            }
            SimError::SonarGeometry(m) => write!(f, "sonar geometry: {m}"),
            SimError::SonarExcitation(m) => write!(f, "sonar excitation: {m}"),
            SimError::SonarConfig(m) => write!(f, "sonar config: {m}"),
            SimError::FrameSize { got, expected } => write!(
                f,
                "sonar render: buffer has {got} samples, frame needs {expected}"
            ),
            SimError::ReflectorOutOfRange(r) => {
                write!(f, "sonar render: reflector {r:?} out of range")
            }
        }
    }
}

impl std::error::Error for SimError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            SimError::NoiseDistribution { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// Callers that report errors as text keep using `?` into `String`.
impl From<SimError> for String {
    fn from(e: SimError) -> String {
        e.to_string()
    }
}
