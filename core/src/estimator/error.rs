//! What an estimator step or set-up refuses.

/// Why an estimator step or set-up failed. The estimator state is untouched
/// whenever one of these is returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    /// A reading of the measurement is NaN or infinite.
    #[error("non-finite measurement: {which} {index} = {value}")]
    NonFiniteMeasurement {
        /// `"cable length"`, `"tracker path"` or `"range"`.
        which: &'static str,
        /// Index (0-based) of the reading.
        index: usize,
        /// The reading.
        value: f64,
    },
    /// The acceleration hint is not finite.
    #[error("non-finite acceleration hint {0:?}")]
    NonFiniteAcceleration([f64; 3]),
    /// The time step is not a finite positive number.
    #[error("time step must be finite and > 0, got {0}")]
    InvalidTimeStep(f64),
    /// A parameter is out of its valid range.
    #[error("estimator parameter {name} = {value} is invalid: {why}")]
    InvalidParameter {
        /// Field name in [`super::EstimatorParams`].
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// What it must satisfy.
        why: &'static str,
    },
    /// Direct kinematics (Gauss-Newton) from the initial guess did not
    /// converge, or converged to a pose inconsistent with the rod length.
    #[error("direct kinematics of the {sensor} failed from guess {guess:?}: {why}")]
    DirectKinematics {
        /// `"cable robot"` or `"laser trackers"`.
        sensor: &'static str,
        /// The initial guess used.
        guess: [f64; 3],
        /// What went wrong.
        why: String,
    },
    /// Neither the cables nor the trackers have fixed their point for too
    /// long ([`super::BLIND_LIMIT_PERIODS`]): the estimate would drift where no
    /// sensor sees it, and the robot with it.
    #[error("too few sensors for {periods} periods: {what}")]
    TooFewSensors {
        /// Periods without a fix.
        periods: u32,
        /// What is missing.
        what: &'static str,
    },
    /// The estimate reached a degenerate geometry: a point on a pulley or
    /// tracker, a singular innovation covariance, or the rod along ±y where
    /// θ of eq. 11 is undefined.
    #[error("degenerate geometry: {0}")]
    Degenerate(&'static str),
}
