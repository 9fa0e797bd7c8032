//! riplmi: synthesis, verification and simulation of delay-robust LMI controllers for uncertain
//! time-delay systems with Lipschitz nonlinearities.
//!
//! Data flow, one module a stage: [`system`] → [`synthesis`] (via the [`lmi`] layer on Clarabel) →
//! [`certificate`] (independent verification, with [`spectrum`]) → [`controller`].

pub mod error;
pub mod gainfile;
pub mod limits;
pub mod linalg;
pub mod lmi;

pub use error::{Error, Result};
pub mod system;
pub mod lipschitz;
pub mod spectrum;
pub mod certificate;
pub mod synthesis;
pub mod analysis;

/// The PyO3 bindings (`riplmi._native`), behind the `python` feature.
#[cfg(feature = "python")]
pub mod python;
pub mod controller;
pub mod estimator;
pub mod metrics;
pub mod rollout;
pub mod paper;
pub mod dde;
pub mod trajectory;
