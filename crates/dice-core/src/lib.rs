//! `dice-core` owns what every other dice crate shares and what needs neither
//! Burn nor a file format: the covariance maths in `f64` ([`covariance`]: the
//! LDL parameterisation of the paper's Eq. 10–12 both ways, log-determinants,
//! the KL divergence of Eq. 5, the Gaussian log-likelihood, R ⊔ C), the stable
//! carry-over of the sequence model of errors ([`carry_over`]), planar
//! poses ([`se2`]: one `wrap_angle`, ⊕ and ⊖), the names of a run directory's
//! model files ([`layout`]), the error type of every
//! file reader and writer ([`FileError`]: the path, the line, what was expected),
//! and how every file is written ([`atomic`]: replaced whole, never over what dice
//! did not make).
//!
//! It depends on nalgebra, thiserror and libc only, so a program that consumes
//! dice's covariances can use it without compiling a neural-network framework.

pub mod atomic;
pub mod carry_over;
pub mod covariance;
mod error;
pub mod layout;
pub mod se2;

pub use error::{FileError, open_regular, read_regular, read_regular_to_string};
