//! `pdwlab stats …`: the analysis crate's statistics over CSV files, one
//! JSON object printed per call.

use std::collections::BTreeMap;
use std::path::Path;

use analysis::bootstrap::{self, Method, Settings};
use analysis::factorial::{self, Cells};
use analysis::speed::{self, Episode};
use analysis::table::CsvTable;
use analysis::ttest::{self, Alternative};
use anyhow::{Result, bail};
use serde_json::json;

/// Paired t-test of mean(a − b); rows pair by position.
pub fn paired_t(csv: &Path, a: &str, b: &str, alternative: &str) -> Result<()> {
    let t = CsvTable::read(csv)?;
    let alt: Alternative = alternative.parse()?;
    let r = ttest::paired(&t.numbers(a)?, &t.numbers(b)?, alt, 0.95)?;
    println!(
        "{}",
        json!({"n": r.n, "mean_diff": r.mean_diff, "t": r.t, "df": r.df, "p": r.p,
               "ci_low": r.ci_low, "ci_high": r.ci_high})
    );
    Ok(())
}

/// Bootstrap interval of a column's mean.
pub fn bootstrap(
    csv: &Path,
    col: &str,
    method: &str,
    resamples: usize,
    confidence: f64,
    seed: u64,
) -> Result<()> {
    let t = CsvTable::read(csv)?;
    let method: Method = method.parse()?;
    let r = bootstrap::mean_interval(
        &t.numbers(col)?,
        &Settings {
            method,
            resamples,
            confidence,
            seed,
        },
    )?;
    println!(
        "{}",
        json!({"estimate": r.estimate, "low": r.low, "high": r.high})
    );
    Ok(())
}

/// 2 × 2 factorial decomposition from columns seed, a, b, y.
pub fn factorial(csv: &Path) -> Result<()> {
    let t = CsvTable::read(csv)?;
    let (seeds, a, b, y) = (
        t.integers("seed")?,
        t.integers("a")?,
        t.integers("b")?,
        t.numbers("y")?,
    );
    let mut by_seed: BTreeMap<u64, [[Option<f64>; 2]; 2]> = BTreeMap::new();
    for (row, (((s, a), b), y)) in seeds.iter().zip(&a).zip(&b).zip(&y).enumerate() {
        if *a > 1 || *b > 1 {
            bail!("{}: row {}: a and b must be 0 or 1", t.path(), row + 1);
        }
        let cell = &mut by_seed.entry(*s).or_default()[*a as usize][*b as usize];
        if cell.is_some() {
            bail!(
                "{}: row {}: seed {s} has cell a={a}, b={b} twice",
                t.path(),
                row + 1
            );
        }
        *cell = Some(*y);
    }
    let mut cells = Vec::new();
    for (seed, c) in by_seed {
        let get = |i: usize, j: usize| {
            c[i][j]
                .ok_or_else(|| anyhow::anyhow!("{}: seed {seed} lacks cell a={i}, b={j}", t.path()))
        };
        cells.push(Cells {
            seed,
            y: [[get(0, 0)?, get(0, 1)?], [get(1, 0)?, get(1, 1)?]],
        });
    }
    let f = factorial::decompose(&cells)?;
    println!(
        "{}",
        json!({"effect_a": f.effect_a, "effect_b": f.effect_b, "both": f.both,
               "additive": f.additive, "interaction": f.interaction,
               "interaction_t": f.interaction_t, "interaction_p_less": f.interaction_p_less})
    );
    Ok(())
}

/// Speed-matched means from columns condition, seed, speed, value.
pub fn speed_matched(csv: &Path, bin_width: f64) -> Result<()> {
    let t = CsvTable::read(csv)?;
    let (cond, seed, sp, val) = (
        t.strings("condition")?,
        t.integers("seed")?,
        t.numbers("speed")?,
        t.numbers("value")?,
    );
    let episodes: Vec<Episode> = cond
        .into_iter()
        .zip(seed)
        .zip(sp)
        .zip(val)
        .map(|(((condition, seed), speed), value)| Episode {
            condition,
            seed,
            speed,
            value,
        })
        .collect();
    let r = speed::compare(&episodes, bin_width, None)?;
    println!(
        "{}",
        json!({"range": r.range, "conditions": r.conditions, "bins": r.bins})
    );
    Ok(())
}
