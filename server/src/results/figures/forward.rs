//! Fig. cot_decomp (Sec. V-A).

use crate::results::figures::{DrawError, colour, err, legend, note, svg, top};
use crate::results::records::{Selection, finite};
use crate::results::reduce::{mean, msd};
use crate::store::StudyEpisode;
use analysis::describe::MeanSd;
use plotters::prelude::*;
use std::collections::BTreeMap;

/// One bar of Fig. cot_decomp.
#[derive(Clone, Debug, PartialEq)]
pub struct CotBar {
    /// Condition label.
    pub label: String,
    /// Commanded speed [m/s].
    pub speed: f64,
    /// CoT⁺, CoT⁻ and total CoT across seeds (each seed: its episodes' mean).
    pub pos: MeanSd,
    /// CoT⁻.
    pub neg: MeanSd,
    /// CoT.
    pub total: MeanSd,
}

/// Fig. cot_decomp's bars, by condition (definition order) then speed.
pub fn cot_decomp_data(labels: &[(String, String)], episodes: &[StudyEpisode]) -> Vec<CotBar> {
    // (condition, speed mm/s) → per seed (CoT⁺, CoT⁻, CoT).
    type PerSeed = BTreeMap<u64, [Vec<f64>; 3]>;
    let mut per: BTreeMap<(String, i64), PerSeed> = BTreeMap::new();
    for e in Selection::FixedSpeed.of(episodes) {
        let r = &e.row.record;
        let (Some(p), Some(n), Some(c)) = (
            finite(r.metrics.cot_pos),
            finite(r.metrics.cot_neg),
            finite(r.metrics.cot),
        ) else {
            continue;
        };
        let key = (e.condition.clone(), (e.row.speed * 1000.0).round() as i64);
        let s = per.entry(key).or_default().entry(e.seed).or_default();
        s[0].push(p);
        s[1].push(n);
        s[2].push(c);
    }
    let mut out = Vec::new();
    for (id, label) in labels {
        for ((cond, speed), seeds) in per.range((id.clone(), i64::MIN)..=(id.clone(), i64::MAX)) {
            debug_assert_eq!(cond, id);
            let seed_means =
                |k: usize| -> Vec<f64> { seeds.values().filter_map(|s| mean(&s[k])).collect() };
            let (Some(pos), Some(neg), Some(total)) = (
                msd(&seed_means(0)),
                msd(&seed_means(1)),
                msd(&seed_means(2)),
            ) else {
                continue;
            };
            out.push(CotBar {
                label: label.clone(),
                speed: *speed as f64 / 1000.0,
                pos,
                neg,
                total,
            });
        }
    }
    out
}

/// Fig. cot_decomp: grouped bars, one group per speed, one bar per
/// condition, CoT⁺ dark below CoT⁻ light, s.d. of total CoT as error bar.
pub fn draw_cot_decomp(labels: &[(String, String)], bars: &[CotBar]) -> Result<String, DrawError> {
    svg(900, 480, |root| {
        let speeds: Vec<f64> = {
            let mut s: Vec<f64> = bars.iter().map(|b| b.speed).collect();
            s.sort_by(f64::total_cmp);
            s.dedup();
            s
        };
        let ymax = top(bars
            .iter()
            .map(|b| b.total.mean + b.total.sd)
            .fold(0.0, f64::max));
        let n = labels.len().max(1) as f64;
        let mut chart = ChartBuilder::on(root)
            .caption("Cost of transport by commanded speed", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(-0.5f64..(speeds.len().max(1) as f64 - 0.5), 0f64..ymax)
            .map_err(err)?;
        let labels_at = speeds.clone();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(speeds.len().max(1))
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    labels_at
                        .get(i as usize)
                        .map(|v| format!("{v:.1} m/s"))
                        .unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_desc("CoT")
            .x_desc("commanded speed")
            .draw()
            .map_err(err)?;
        if bars.is_empty() {
            return note(root, "No fixed-speed episodes with CoT yet.");
        }
        let width = 0.8 / n;
        for (ci, (_, label)) in labels.iter().enumerate() {
            let c = colour(ci);
            let mine: Vec<&CotBar> = bars.iter().filter(|b| &b.label == label).collect();
            let x0 = |b: &CotBar| {
                let si = speeds.iter().position(|s| *s == b.speed).unwrap_or(0) as f64;
                si - 0.4 + ci as f64 * width
            };
            chart
                .draw_series(mine.iter().map(|b| {
                    let x = x0(b);
                    Rectangle::new([(x, 0.0), (x + width * 0.9, b.pos.mean)], c.filled())
                }))
                .map_err(err)?
                .label(label.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
            chart
                .draw_series(mine.iter().map(|b| {
                    let x = x0(b);
                    Rectangle::new(
                        [(x, b.pos.mean), (x + width * 0.9, b.pos.mean + b.neg.mean)],
                        c.mix(0.4).filled(),
                    )
                }))
                .map_err(err)?;
            chart
                .draw_series(mine.iter().map(|b| {
                    let xm = x0(b) + width * 0.45;
                    PathElement::new(
                        vec![
                            (xm, b.total.mean - b.total.sd),
                            (xm, b.total.mean + b.total.sd),
                        ],
                        BLACK.stroke_width(1),
                    )
                }))
                .map_err(err)?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft)
    })
}
