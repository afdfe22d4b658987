//! # analysis — the statistics a paper needs, from run records
//!
//! Mean ± s.d. across seeds ([`describe`]); paired and one-sample t-tests
//! ([`ttest`]); bootstrap intervals over episodes ([`bootstrap`]);
//! speed-matched comparisons ([`speed`]); when stepping emerges ([`emergence`]); the 2 × 2 factorial
//! decomposition ([`factorial`]); CSV input with errors that name the
//! column and row ([`table`]); result tables as CSV and LaTeX ([`report`]).
//! Knows nothing of simulation or HTTP.
#![deny(missing_docs)]

pub mod bootstrap;
pub mod contrast;
pub mod describe;
pub mod emergence;
pub mod error;
pub mod factorial;
pub mod report;
pub mod speed;
pub mod table;
pub mod ttest;

pub use error::{AnalysisError, Result};
