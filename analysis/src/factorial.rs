//! The 2 × 2 factorial decomposition of Table `tab:factorial`: per seed,
//! each effect in percent of that seed's baseline cell, the additive
//! prediction, the interaction, and its one-sample t-test.

use serde::Serialize;

use crate::describe::{MeanSd, mean_sd, percent_change};
use crate::error::{AnalysisError, Result};
use crate::ttest::{Alternative, one_sample};

/// One seed's four cells: y[a][b], with y[0][0] the baseline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cells {
    /// Seed.
    pub seed: u64,
    /// The metric per cell.
    pub y: [[f64; 2]; 2],
}

/// The decomposition, each effect as mean ± s.d. over seeds [% of baseline].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Factorial {
    /// Factor a alone: (y10 − y00)/y00.
    pub effect_a: MeanSd,
    /// Factor b alone: (y01 − y00)/y00.
    pub effect_b: MeanSd,
    /// Both: (y11 − y00)/y00.
    pub both: MeanSd,
    /// Additive prediction: effect_a + effect_b, per seed.
    pub additive: MeanSd,
    /// Interaction: both − additive, per seed.
    pub interaction: MeanSd,
    /// One-sample t of the per-seed interactions against 0.
    pub interaction_t: f64,
    /// One-sided p (interaction < 0).
    pub interaction_p_less: f64,
    /// Seeds used.
    pub seeds: usize,
}

/// Decomposes per-seed cells (at least two seeds).
pub fn decompose(cells: &[Cells]) -> Result<Factorial> {
    if cells.len() < 2 {
        return Err(AnalysisError::invalid(
            "seeds",
            format!(
                "need at least 2 seeds with all four cells, got {}",
                cells.len()
            ),
        ));
    }
    let mut ea = Vec::new();
    let mut eb = Vec::new();
    let mut both = Vec::new();
    for c in cells {
        let base = c.y[0][0];
        ea.push(percent_change(base, c.y[1][0])?);
        eb.push(percent_change(base, c.y[0][1])?);
        both.push(percent_change(base, c.y[1][1])?);
    }
    let additive: Vec<f64> = ea.iter().zip(&eb).map(|(a, b)| a + b).collect();
    let interaction: Vec<f64> = both.iter().zip(&additive).map(|(x, y)| x - y).collect();
    let t = one_sample(&interaction, Alternative::Less, 0.95)?;
    Ok(Factorial {
        effect_a: mean_sd(&ea)?,
        effect_b: mean_sd(&eb)?,
        both: mean_sd(&both)?,
        additive: mean_sd(&additive)?,
        interaction: mean_sd(&interaction)?,
        interaction_t: t.t,
        interaction_p_less: t.p,
        seeds: cells.len(),
    })
}
